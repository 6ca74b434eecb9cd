"""Import another git revision of the package beside the working tree's, for same-process comparisons.

``load_revision("main")`` extracts that revision's ``core/`` (and the package ``__init__.py``) with
``git archive`` into a temporary folder and registers it as the package ``facerecon_<rev>``, so
``facerecon_main.core.recognition.recognition`` runs the old code while ``facerecon.core...`` runs the
new, in one process on the same data (machine load then affects both alike).
"""

import argparse
import functools
import importlib
import importlib.util
import inspect
import io
import re
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def load_revision(rev: str, paths=("__init__.py", "core")):
    """The package of git revision ``rev`` (its ``paths`` only), imported as ``facerecon_<rev>``."""
    name = "facerecon_" + re.sub(r"\W", "_", rev)
    if name in sys.modules:
        return sys.modules[name]
    try:
        data = subprocess.run(["git", "-C", str(ROOT), "archive", rev, *paths], check=True,
                              capture_output=True).stdout
    except subprocess.CalledProcessError as exc:
        raise SystemExit(f"git archive {rev} failed: {exc.stderr.decode().strip()}") from None
    folder = Path(tempfile.mkdtemp(prefix=f"{name}_"))
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(folder, filter="data")
    spec = importlib.util.spec_from_file_location(name, folder / "__init__.py", submodule_search_locations=[str(folder)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def submodule(package, dotted: str):
    """``package``'s submodule ``dotted`` (e.g. ``"core.recognition.recognition"``)."""
    return importlib.import_module(f"{package.__name__}.{dotted}")


def recognition_icp(partial_icp):
    """``partial_icp`` steered as recognition steers it (``steer="kept"`` at every p-rate, as
    ``core.recognition.match_scores`` passes it), for revisions with and without ``steer``: before
    it, the kept pairs were the only steering."""
    if "steer" not in inspect.signature(partial_icp).parameters:
        return partial_icp
    return functools.partial(partial_icp, steer="kept")


def comparison_parser(doc: str, repeats: int) -> argparse.ArgumentParser:
    """The arguments of a same-process comparison on the scan scenes: ``--baseline`` (a git revision),
    ``--split`` (a split of ``icp_scenes``) and ``--repeats``; ``doc``'s first paragraph describes it."""
    from icp_scenes import SPLITS

    parser = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    parser.add_argument("--baseline", default="main", help="git revision to compare the work tree with")
    parser.add_argument("--split", choices=list(SPLITS), default="held-out")
    parser.add_argument("--repeats", type=int, default=repeats)
    return parser
