# facerecon: the two commands a user needs are `make demo` and `make test`.
PYTHON311 ?= $(shell command -v python3.11 2>/dev/null)
VENV      := .venv
PY        := $(VENV)/bin/python
STAMP     := $(VENV)/.installed

.PHONY: venv test test-core test-blender demo extension bench clean

venv: $(STAMP)

$(STAMP): requirements.txt
	@if [ -z "$(PYTHON311)" ]; then \
	  echo "error: Python 3.11 is required (Blender 5.0 runs 3.11); install it or pass PYTHON311=/path/to/python3.11" >&2; exit 1; fi
	@$(PYTHON311) -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 11) else 1)' || \
	  { echo "error: $(PYTHON311) is not Python 3.11" >&2; exit 1; }
	$(PYTHON311) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	@touch $(STAMP)

test: venv
	$(PY) -m pytest -q tests/core
	$(PY) -m pytest -q tests/blender

test-core: venv
	$(PY) -m pytest -q tests/core

test-blender: venv
	$(PY) -m pytest -q tests/blender

demo: venv
	$(PY) demo/make_demo.py

# Downloads the pinned scipy/OpenCV wheels into wheels/ (cached), builds and validates
# dist/facerecon-<version>-<platform>.zip for each platform, installs this platform's zip as a check.
extension: venv
	$(PY) scripts/build_extension.py

# The quick benchmarks (a few minutes): bridge, partial ICP against Open3D, alignment, CPD against pycpd.
# The long evaluations (align_robustness, identify, deformation_comparison, photo_depth, photo_thesis,
# scripts/expression_experiment.py) are run one by one; see README "Accuracy and speed".
bench: venv
	$(PY) -m pip install --quiet -r requirements-bench.txt
	$(PY) benchmarks/bridge.py
	$(PY) benchmarks/icp.py
	$(PY) benchmarks/align.py
	$(PY) benchmarks/cpd.py --repeats 1 --skip-table

clean:
	rm -rf dist build demo/out .pytest_cache
