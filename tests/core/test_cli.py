"""The shared script helpers: Blender-style argv, one-line errors with exit 2, strict JSON."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"
sys.path.insert(0, str(SCRIPTS))
import _cli  # noqa: E402

PROGRAM = r"""
import sys
sys.path.insert(0, SCRIPTS)
import _cli

def main(argv):
    parser = _cli.ArgumentParser(description="demo")
    parser.add_argument("mesh")
    parser.add_argument("--count", type=int, default=1)
    args = parser.parse_args(argv)
    if args.mesh == "bad":
        raise ValueError("mesh 'bad' has no faces\nsecond line")
    if args.mesh == "missing":
        open("/nonexistent/file.ply")
    print("ok", args.mesh, args.count)
    return 0

_cli.run(main)
"""


@pytest.fixture(scope="module")
def script(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli") / "demo_script.py"
    path.write_text(PROGRAM.replace("SCRIPTS", repr(str(SCRIPTS))))
    return path


@pytest.fixture
def run_script(script):
    def run(*args):
        return subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True)

    return run


def test_script_argv_takes_what_follows_the_double_dash():
    assert _cli.script_argv(["blender", "--background", "--python", "x.py", "--", "a", "--n", "2"]) == ["a", "--n", "2"]
    assert _cli.script_argv(["x.py", "a", "b"]) == ["a", "b"]
    assert _cli.script_argv(["x.py", "--"]) == []


def test_success_and_blender_style_arguments(run_script):
    out = run_script("face.ply", "--count", "3")
    assert out.returncode == 0 and out.stdout.strip() == "ok face.ply 3"
    out = run_script("--", "face.ply")
    assert out.returncode == 0 and out.stdout.strip() == "ok face.ply 1"


@pytest.mark.parametrize("args, words", [
    ((), "required"),
    (("x", "--count", "many"), "invalid int"),
    (("x", "--bogus"), "unrecognized"),
    (("bad",), "no faces second line"),
    (("missing",), "No such file"),
])
def test_errors_are_one_line_on_stderr_with_exit_code_2(run_script, args, words):
    out = run_script(*args)
    assert out.returncode == 2
    assert out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "error" in lines[0]


def test_help_exits_zero(run_script):
    out = run_script("--help")
    assert out.returncode == 0 and "--count" in out.stdout


@dataclasses.dataclass(frozen=True)
class _Result:
    rotation: np.ndarray
    rms: float


def test_write_json_converts_numpy_dataclasses_and_non_finite(tmp_path):
    data = {
        "result": _Result(np.eye(2), np.float32(0.5)),
        "counts": np.arange(3, dtype=np.int64),
        "flag": np.bool_(True),
        "nan": float("nan"),
        "values": np.array([1.0, np.inf]),
        "path": tmp_path,
        7: (1, 2),
    }
    target = tmp_path / "sub" / "out.json"
    _cli.write_json(target, data)
    loaded = json.loads(target.read_text())
    assert loaded == {
        "result": {"rotation": [[1.0, 0.0], [0.0, 1.0]], "rms": 0.5},
        "counts": [0, 1, 2], "flag": True, "nan": None, "values": [1.0, None],
        "path": str(tmp_path), "7": [1, 2],
    }


@pytest.mark.parametrize("text", ["nan", "inf", "-inf", "NaN"])
def test_finite_float_refuses_nan_and_inf(text):
    import argparse

    with pytest.raises(argparse.ArgumentTypeError, match="finite number"):
        _cli.finite_float(text)
    assert _cli.finite_float("2.5") == 2.5


def test_check_output_finds_what_could_not_be_written_later(tmp_path):
    (tmp_path / "file").write_text("x")
    (tmp_path / "folder").mkdir()
    _cli.check_output(tmp_path / "new" / "deeper" / "r.json", "--json")  # folders to be created: fine
    _cli.check_output("-", "--json")
    _cli.check_output(None, "--csv")
    assert not (tmp_path / "new").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["file", "folder"]
    with pytest.raises(NotADirectoryError, match="is a file, not a folder"):
        _cli.check_output(tmp_path / "file" / "r.json", "--json")
    with pytest.raises(IsADirectoryError, match="is a folder"):
        _cli.check_output(tmp_path / "folder", "--json")
    with pytest.raises(ValueError, match="must end in .npz"):
        _cli.check_output(tmp_path / "scores.dat", "--npz", (".npz",))
    with pytest.raises(ValueError, match="OpenCV cannot write '.xyz'"):
        _cli.check_output(tmp_path / "fig.xyz", "--plot", image=True)
    _cli.check_output(tmp_path / "fig.png", "--plot", image=True)
    with pytest.raises(NotADirectoryError):
        _cli.check_output_folder(tmp_path / "file", "--out")
    _cli.check_output_folder(tmp_path / "folder", "--out")
    assert (tmp_path / "file").read_text() == "x" and list((tmp_path / "folder").iterdir()) == []
