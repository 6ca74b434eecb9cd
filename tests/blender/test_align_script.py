"""scripts/align.py end to end: raw scans in, aligned / cropped PLY and JSON (input coordinates) out."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))
import _bootstrap  # noqa: E402,F401

from facerecon.core.face.synthetic import synthetic_face  # noqa: E402
from facerecon.core.geometry import rigid  # noqa: E402
from facerecon.evaluation import scanner  # noqa: E402


def write_obj(path, v, f):
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    path.write_text("\n".join(lines) + "\n")


def read_ply_vertex_count(path):
    for line in path.read_bytes().split(b"end_header")[0].decode().splitlines():
        if line.startswith("element vertex"):
            return int(line.split()[-1])
    raise AssertionError("no vertex element")


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    root = tmp_path_factory.mktemp("align")
    face = synthetic_face(n_vertices=5000)
    truth = {}
    for name, seed in (("a.obj", 1), ("b.obj", 2)):
        rng = np.random.default_rng(seed)
        pose = (rigid.euler_xyz(*rng.uniform(-25, 25, 3)), rng.uniform(-100, 100, 3))
        raw = scanner.raw_head_scan(face.vertices, face.faces, rng, pose=pose, spacing=2.5, noise=0.2)
        write_obj(root / name, raw.vertices, raw.faces)
        truth[name] = (raw.nose_tip, raw.symmetry_normal)
    return root, truth


def run(*args):
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "align.py"), *map(str, args)],
                          capture_output=True, text=True)


def test_aligned_and_cropped_meshes_and_a_json_in_input_coordinates(scans, tmp_path):
    root, truth = scans
    out = run(root / "a.obj", root / "b.obj", "--out", tmp_path / "out", "--crop", "--decimate", "1500",
              "--json", tmp_path / "r.json")
    assert out.returncode == 0, out.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["crop"] and report["decimate"] == 1500
    for entry in report["results"]:
        name = Path(entry["input"]).name
        tip, normal = truth[name]
        # the scan's pixel pitch is 2.5 mm: the tip lands 2.9-3.1 mm off on scan "a" on both Blender lines
        # (numpy 1.26 / 2.3 differ in the last digits); the tip statistics are benchmarks/align_robustness.py's
        assert np.linalg.norm(np.array(entry["nose_tip"]) - tip) < 3.5
        assert np.dot(entry["symmetry_plane"]["normal"], normal) > np.cos(np.radians(2.0))
        m = np.array(entry["matrix"])
        np.testing.assert_allclose((m @ np.r_[entry["nose_tip"], 1.0])[:3], 0.0, atol=1e-6)  # input -> canonical
        base = (m @ np.r_[entry["nose_base"], 1.0])[:3]
        assert base[1] > 20.0
        assert 0 < entry["symmetry_residual_mm"] < 1.5 and entry["seconds"]["total"] > 0
        ply = Path(entry["output"])
        assert ply.name == f"{Path(name).stem}_face.ply" and ply.exists()
        assert read_ply_vertex_count(ply) == entry["output_vertices"]
        assert abs(entry["output_vertices"] - 1500) < 0.1 * 1500


def test_without_crop_the_whole_scan_is_written_aligned(scans, tmp_path):
    root, _ = scans
    out = run(root / "a.obj", "--out", tmp_path, "--json", tmp_path / "r.json")
    assert out.returncode == 0, out.stderr
    entry = json.loads((tmp_path / "r.json").read_text())["results"][0]
    assert entry["output_vertices"] == entry["vertices"]
    assert (tmp_path / "a_aligned.ply").exists()


def test_not_a_face_and_bad_arguments_exit_2(scans, tmp_path):
    root, _ = scans
    th, ph = np.meshgrid(np.linspace(0, np.pi, 20), np.linspace(0, 2 * np.pi, 40, endpoint=False), indexing="ij")
    v = 80 * np.c_[(np.sin(th) * np.cos(ph)).ravel(), (np.sin(th) * np.sin(ph)).ravel(), np.cos(th).ravel()]
    f = [[i * 40 + j, i * 40 + (j + 1) % 40, (i + 1) * 40 + (j + 1) % 40] for i in range(19) for j in range(40)]
    write_obj(tmp_path / "ball.obj", v, np.array(f))
    out = run(root / "a.obj", tmp_path / "ball.obj", "--out", tmp_path, "--json", tmp_path / "r.json")
    assert out.returncode == 2 and "could not find a face" in out.stderr
    results = json.loads((tmp_path / "r.json").read_text())["results"]
    assert "error" in results[1] and "nose_tip" in results[0]  # the good one is still written
    for args in (["--out", tmp_path, "--json", tmp_path / "x.json"],  # no input
                 [tmp_path / "missing.obj", "--out", tmp_path, "--json", tmp_path / "x.json"],
                 [root / "a.obj", "--out", tmp_path, "--json", tmp_path / "x.json", "--decimate", "2"],
                 [root / "a.obj", "--out", tmp_path, "--json", tmp_path / "x.json", "--ellipse", "0", "20", "0", "80"]):
        bad = run(*args)
        assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
    assert run("--help").returncode == 0


REAL_SCAN = _bootstrap.SHARED_DATA / "real_scans" / "gavabdb" / "cara52_frontal2.xyz"


@pytest.mark.skipif(not REAL_SCAN.exists(), reason=f"real scans not present: {REAL_SCAN}")
def test_a_real_scanner_point_cloud_is_triangulated_aligned_and_cropped(tmp_path):
    out = run(REAL_SCAN, "--out", tmp_path, "--json", tmp_path / "r.json", "--crop", "--decimate", "2000")
    assert out.returncode == 0, out.stderr
    entry = json.loads((tmp_path / "r.json").read_text())["results"][0]
    assert entry["input_kind"] == "range image" and entry["faces"] > 1.7 * entry["vertices"]
    assert entry["symmetry_residual_mm"] < 1.5
    assert 1800 <= read_ply_vertex_count(Path(entry["output"])) <= 2200


def test_same_stems_and_unwritable_outputs_are_refused_before_any_work(scans, tmp_path):
    root, _ = scans
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    for folder in ("a", "b"):
        (tmp_path / folder / "p0.obj").write_text((root / "a.obj").read_text())
    (tmp_path / "p0.ply").write_bytes(b"")  # same stem as p0.obj, another extension
    (tmp_path / "file").write_text("x")
    for inputs, json_path, words in (
        ((tmp_path / "a" / "p0.obj", tmp_path / "b" / "p0.obj"), tmp_path / "r.json", "share the name 'p0'"),
        ((tmp_path / "a" / "p0.obj", tmp_path / "p0.ply"), tmp_path / "r.json", "share the name 'p0'"),
        ((root / "a.obj",), tmp_path / "file" / "r.json", "is a file, not a folder"),
    ):
        out = run(*inputs, "--out", tmp_path / "out", "--json", json_path)
        assert out.returncode == 2 and words in out.stderr and len(out.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "out").exists() and not (tmp_path / "r.json").exists()


@pytest.mark.parametrize("factor, unit", [(0.001, "metres"), (1000.0, "1/1000 mm")])
def test_a_face_in_other_units_is_named(tmp_path, factor, unit):
    face = synthetic_face(n_vertices=1500)
    write_obj(tmp_path / "f.obj", face.vertices * factor, face.faces)
    out = run(tmp_path / "f.obj", "--out", tmp_path / "out", "--json", tmp_path / "r.json")
    assert out.returncode == 2 and f"looks like {unit}" in out.stderr and "one millimetre" in out.stderr
    assert not (tmp_path / "out").exists()
