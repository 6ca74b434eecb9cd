# facerecon: the two commands a user needs are `make demo` and `make test`.
# Two Blender lines, one venv each: .venv = Python 3.11 + bpy 5.0.1 (Blender 4.2 - 5.0, numpy 1.26),
# .venv313 = Python 3.13 + bpy 5.2.3 (Blender 5.1 and later, numpy 2).
comma := ,
# The first of python<V> on PATH, pyenv's versions and /usr(/local)/bin that runs and is Python <V>
# (a pyenv shim on PATH may exist and still fail when that version is not selected).
find_python = $(shell for p in python$(1) $${PYENV_ROOT:-$$HOME/.pyenv}/versions/$(1)*/bin/python$(1) \
  /usr/local/bin/python$(1) /usr/bin/python$(1); do \
  "$$p" -c 'import sys; sys.exit(sys.version_info[:2] != ($(subst .,$(comma),$(1))))' >/dev/null 2>&1 \
  && { command -v "$$p"; break; }; done)
ifndef PYTHON311
PYTHON311 := $(call find_python,3.11)
endif
ifndef PYTHON313
PYTHON313 := $(call find_python,3.13)
endif
VENV      := .venv
PY        := $(VENV)/bin/python
STAMP     := $(VENV)/.installed
VENV313   := .venv313
PY313     := $(VENV313)/bin/python
STAMP313  := $(VENV313)/.installed

.PHONY: venv venv311 venv313 test test-core test-blender test311 test313 demo extension bench clean

venv: venv311 venv313
venv311: $(STAMP)
venv313: $(STAMP313)

$(STAMP): requirements.txt
	@if [ -z "$(PYTHON311)" ]; then \
	  echo "error: Python 3.11 is missing (Blender 4.2 - 5.0 run Python 3.11; bpy 5.0.1 needs it): install it (e.g. pyenv install 3.11) or pass PYTHON311=/path/to/python3.11" >&2; exit 1; fi
	@$(PYTHON311) -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 11) else 1)' || \
	  { echo "error: $(PYTHON311) is not Python 3.11" >&2; exit 1; }
	$(PYTHON311) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	@touch $(STAMP)

$(STAMP313): requirements-py313.txt
	@if [ -z "$(PYTHON313)" ]; then \
	  echo "error: Python 3.13 is missing (Blender 5.1 and later run Python 3.13; bpy 5.2.3 needs it): install it (e.g. pyenv install 3.13) or pass PYTHON313=/path/to/python3.13" >&2; exit 1; fi
	@$(PYTHON313) -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 13) else 1)' || \
	  { echo "error: $(PYTHON313) is not Python 3.13" >&2; exit 1; }
	$(PYTHON313) -m venv $(VENV313)
	$(PY313) -m pip install --quiet --upgrade pip
	$(PY313) -m pip install --quiet -r requirements-py313.txt
	@touch $(STAMP313)

# Core and Blender tests on both lines, the two lines side by side (one core each); each line's
# output is printed in one piece when it ends.
test:
	@$(MAKE) --no-print-directory --output-sync=target -j2 test311 test313

test311: venv311
	$(PY) -m pytest -q tests/core
	$(PY) -m pytest -q tests/blender

test313: venv313
	$(PY313) -m pytest -q tests/core
	$(PY313) -m pytest -q tests/blender

test-core: venv
	$(PY) -m pytest -q tests/core
	$(PY313) -m pytest -q tests/core

test-blender: venv
	$(PY) -m pytest -q tests/blender
	$(PY313) -m pytest -q tests/blender

demo: venv311
	$(PY) demo/make_demo.py

# Downloads the pinned scipy/OpenCV wheels of both lines into wheels/ (cached), builds and validates
# dist/facerecon-<version>-<line>-<platform>.zip for each line and platform, installs this platform's
# zip of each line into that line's bpy as a check.
extension: venv
	$(PY) scripts/build_extension.py --bpy-python $(PY313)

# The quick benchmarks (a few minutes): bridge, partial ICP against Open3D, alignment, CPD against pycpd.
# The long evaluations (align_robustness, identify, deformation_comparison, photo_depth, photo_thesis,
# scripts/expression_experiment.py) are run one by one; see README "Accuracy and speed".
bench: venv311
	$(PY) -m pip install --quiet -r requirements-bench.txt
	$(PY) benchmarks/bridge.py
	$(PY) benchmarks/icp.py
	$(PY) benchmarks/align.py
	$(PY) benchmarks/cpd.py --repeats 1 --skip-table

clean:
	rm -rf dist build demo/out .pytest_cache
