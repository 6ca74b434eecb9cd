"""What every script shares: its arguments under Blender, one-line errors, exit codes, JSON output.

A script runs as ``python scripts/NAME.py ARGS`` (bpy module) and as
``blender --background --python scripts/NAME.py -- ARGS``; it exits 0 on success and 2 on bad
arguments or unreadable input, with a one-line reason on stderr.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np


def script_argv(argv: list[str] | None = None) -> list[str]:
    """The script's own arguments: those after ``--`` (Blender's convention), else ``argv[1:]``."""
    argv = sys.argv if argv is None else argv
    if "--" in argv:
        return argv[argv.index("--") + 1:]
    return argv[1:]


def _program_name() -> str:
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None) or (sys.argv[0] if sys.argv else "script")
    return os.path.basename(path)


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose errors are one line on stderr and exit code 2; parses :func:`script_argv`."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("prog", _program_name())
        super().__init__(*args, **kwargs)

    def parse_args(self, args=None, namespace=None):
        return super().parse_args(script_argv() if args is None else args, namespace)

    def error(self, message):
        fail(f"{self.prog}: error: {message} (see --help)")


def finite_float(text: str) -> float:
    """argparse ``type`` for a float that must be finite: ``nan`` and ``inf`` would pass every
    ``<= 0`` check and fail much later, blaming the data."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def check_output(path, what: str, extensions=None, image: bool = False) -> None:
    """ValueError/OSError now when ``path`` could not be written at the end of the work: a wrong
    extension (``extensions``, or one OpenCV cannot write for ``image``), a folder in its place,
    or no permission to write it or to create it in its nearest existing folder (tried with a
    temporary file there, removed at once: permissions alone say nothing for root or a read-only
    disk). ``-`` (stdout) and None pass."""
    if path is None or str(path) == "-":
        return
    p = Path(path)
    if extensions is not None and p.suffix.lower() not in extensions:
        raise ValueError(f"{what} {p} must end in {' or '.join(extensions)}")
    if image:
        import cv2

        if not p.suffix or not cv2.haveImageWriter(str(p)):
            raise ValueError(f"{what} {p}: OpenCV cannot write '{p.suffix or '(no extension)'}' images; use .png")
    if p.is_dir():
        raise IsADirectoryError(f"{what} {p} is a folder, not a file")
    if p.exists():
        try:
            with open(p, "ab"):  # append mode, nothing written: the file stays as it is
                pass
        except OSError as exc:
            raise PermissionError(f"{what} {p} is not writable ({exc.strerror})") from None
        return
    parent = p.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise NotADirectoryError(f"{what} {p}: {parent} is a file, not a folder")
    try:
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as exc:
        raise PermissionError(f"{what} {p}: nothing can be written in {parent} ({exc.strerror})") from None


def with_folder(path) -> Path:
    """``path``, its folder created first (``check_output`` lets outputs name folders to create)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    return p


def check_output_folder(path, what: str) -> None:
    """Like :func:`check_output` for a folder the script creates (or writes into)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise NotADirectoryError(f"{what} {p} is a file, not a folder")
    if p.is_dir():
        check_output(p / "_", what)
        return
    check_output(p, what)


def fail(message: str, code: int = 2):
    """Print ``message`` as one line on stderr and exit with ``code``."""
    print(" ".join(str(message).split()), file=sys.stderr)
    sys.stderr.flush()
    raise SystemExit(code)


def run(main, argv: list[str] | None = None):
    """Call ``main(argv)`` and exit with its return code; ValueError/OSError exit 2 with one line."""
    try:
        code = main(script_argv() if argv is None else argv)
    except (ValueError, OSError) as exc:
        fail(f"{_program_name()}: error: {exc}")
    sys.stdout.flush()
    raise SystemExit(0 if code is None else int(code))


def to_jsonable(value):
    """Plain JSON types from numpy arrays/scalars, dataclasses, paths, sets; NaN/inf become null."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set, frozenset)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        return to_jsonable(value.item())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Path):
        return str(value)
    return value


def write_json(path, data) -> None:
    """Write ``data`` as indented strict JSON to ``path`` (``-`` for stdout), creating the folder."""
    text = json.dumps(to_jsonable(data), indent=2, allow_nan=False) + "\n"
    if str(path) == "-":
        sys.stdout.write(text)
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
