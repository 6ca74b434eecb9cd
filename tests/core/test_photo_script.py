"""scripts/photo_to_points.py as a user runs it: PLY and JSON out, exit 2 with one line on bad input."""

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from facerecon.core.geometry.point_ply import read_point_ply, write_point_ply

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "photo_to_points.py"


def _run(*args, env_cache):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True, text=True,
                          env={"FACERECON_CACHE": str(env_cache), "PATH": "/usr/bin:/bin"})


@pytest.fixture(scope="module")
def photo_png(tmp_path_factory):
    from skimage import data

    path = tmp_path_factory.mktemp("script") / "astronaut.png"
    cv2.imwrite(str(path), data.astronaut()[:, :, ::-1])
    return path


def test_script_writes_the_cloud_the_depth_map_and_a_report(photo_png, tmp_path):
    out, report, depth = tmp_path / "face.ply", tmp_path / "face.json", tmp_path / "depth.npy"
    res = _run(photo_png, "--out", out, "--mode", "brightness", "--cell-size", "2", "--rotate", "0", "0", "30",
               "--depth-map", depth, "--json", report, env_cache=tmp_path)
    assert res.returncode == 0, res.stderr
    info = json.loads(report.read_text())
    points, colours = read_point_ply(out)
    assert len(points) == info["points"] > 5000
    d = np.load(depth)
    assert d.shape == (400, 320) and np.isnan(d).any() and np.isfinite(d).sum() > 4 * len(points) * 0.9
    assert info["face_detected"] and info["source_size"] == [512, 512]
    x0, y0, x1, y1 = info["crop_box"]
    assert 150 < x0 < 180 and 280 < x1 < 300  # around the astronaut's face
    assert info["timing"]["total_ms"] > 0 and info["memory_mb"]["peak_rss"] > info["memory_mb"]["added"] > 0
    assert colours.mean(axis=0)[0] > colours.mean(axis=0)[2]  # skin: more red than blue


def test_prior_mode_and_a_given_box(photo_png, tmp_path):
    out = tmp_path / "prior.ply"
    res = _run(photo_png, "--out", out, "--box", "177", "66", "95", "95", "--cell-size", "4", "--json",
               tmp_path / "r.json", env_cache=tmp_path)
    assert res.returncode == 0, res.stderr
    info = json.loads((tmp_path / "r.json").read_text())
    assert not info["face_detected"] and info["face_box"] == [177, 66, 95, 95]
    assert list(tmp_path.glob("photo_prior_*.npy"))  # the face model was kept for the next run
    res = _run(photo_png, "--out", out, "--cell-size", "4", "--json", tmp_path / "r2.json", env_cache=tmp_path)
    assert res.returncode == 0, res.stderr
    again = json.loads((tmp_path / "r2.json").read_text())
    assert again["points"] == info["points"]
    assert info["memory_mb"]["scipy_imported"] and not again["memory_mb"]["scipy_imported"]  # cached: numpy only


def test_an_unwritable_cache_folder_only_costs_the_rebuild(photo_png, tmp_path):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("a file where the cache folder should be")
    res = _run(photo_png, "--out", tmp_path / "p.ply", "--cell-size", "4", "--json", tmp_path / "r.json",
               env_cache=blocker / "cache")
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "r.json").read_text())["points"] > 2000
    assert blocker.read_text().startswith("a file")


@pytest.mark.parametrize("make, message", [
    (lambda d: d / "missing.png", "not found"),
    (lambda d: (d / "fake.png").write_text("not an image") and d / "fake.png", "cannot decode"),
    (lambda d: cv2.imwrite(str(d / "dot.png"), np.zeros((1, 1, 3), np.uint8)) and d / "dot.png", "1 x 1"),
    (lambda d: cv2.imwrite(str(d / "wall.png"), np.full((200, 200, 3), 128, np.uint8)) and d / "wall.png",
     "no face found"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, make, message):
    res = _run(make(tmp_path), "--out", tmp_path / "x.ply", env_cache=tmp_path)
    assert res.returncode == 2
    assert message in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_bad_arguments_exit_2(photo_png, tmp_path):
    assert _run(photo_png, "--out", tmp_path / "x.obj", env_cache=tmp_path).returncode == 2
    assert _run(photo_png, "--out", tmp_path / "x.ply", "--mode", "magic", env_cache=tmp_path).returncode == 2
    res = _run(photo_png, "--out", tmp_path / "x.ply", "--cell-size", "0", env_cache=tmp_path)
    assert res.returncode == 2 and "cell size" in res.stderr


def test_ply_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    p, c = rng.normal(size=(100, 3)) * 50, rng.random((100, 3))
    write_point_ply(tmp_path / "p.ply", p, c)
    q, c8 = read_point_ply(tmp_path / "p.ply")
    np.testing.assert_allclose(q, p, rtol=1e-6, atol=1e-4)
    np.testing.assert_array_equal(c8, np.rint(c * 255).astype(np.uint8))
    assert (tmp_path / "p.ply").read_bytes().startswith(b"ply\nformat binary_little_endian 1.0\n")


def test_a_truncated_png_is_refused_without_decoder_noise(photo_png, tmp_path):
    blob = photo_png.read_bytes()
    (tmp_path / "cut.png").write_bytes(blob[: len(blob) // 2])
    res = _run(tmp_path / "cut.png", "--out", tmp_path / "x.ply", env_cache=tmp_path)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [res.stderr.strip()] and "truncated PNG" in res.stderr
    assert "libpng" not in res.stderr and not (tmp_path / "x.ply").exists()


def test_unwritable_outputs_are_found_before_any_work(photo_png, tmp_path):
    (tmp_path / "file").write_text("a file, not a folder")
    for option in ("--depth-map", "--json"):
        target = tmp_path / "file" / ("d.npy" if option == "--depth-map" else "r.json")
        res = _run(photo_png, "--out", tmp_path / "x.ply", option, target, env_cache=tmp_path)
        assert res.returncode == 2 and "is a file, not a folder" in res.stderr
        assert not (tmp_path / "x.ply").exists()


def test_nan_arguments_are_refused(photo_png, tmp_path):
    res = _run(photo_png, "--out", tmp_path / "x.ply", "--strength", "nan", env_cache=tmp_path)
    assert res.returncode == 2 and "finite number" in res.stderr


def test_outputs_in_folders_yet_to_be_made_are_written(photo_png, tmp_path):
    out, depth = tmp_path / "new" / "x.ply", tmp_path / "other" / "d.npy"
    res = _run(photo_png, "--out", out, "--depth-map", depth, "--mode", "brightness", "--cell-size", "4",
               env_cache=tmp_path)
    assert res.returncode == 0, res.stderr
    assert out.stat().st_size > 0 and np.load(depth).shape == (400, 320)


def test_face_choice_arguments(photo_png, tmp_path):
    res = _run(photo_png, "--out", tmp_path / "x.ply", "--mode", "brightness", "--face-index", "3", env_cache=tmp_path)
    assert res.returncode == 2 and "face index 3 out of range: 1 face(s) found" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and not (tmp_path / "x.ply").exists()
    res = _run(photo_png, "--out", tmp_path / "x.ply", "--box", 1, 2, 30, 30, "--all-faces", env_cache=tmp_path)
    assert res.returncode == 2 and "--box" in res.stderr
    res = _run(photo_png, "--out", tmp_path / "x.ply", "--face-model", tmp_path / "none.npz", env_cache=tmp_path)
    assert res.returncode == 2 and "no such file" in res.stderr
    res = _run(photo_png, "--out", tmp_path / "all.ply", "--mode", "brightness", "--all-faces", "--json",
               tmp_path / "r.json", env_cache=tmp_path)
    assert res.returncode == 0, res.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert [f["face"] for f in report["faces"]] == [0] and (tmp_path / "all_face0.ply").exists()
