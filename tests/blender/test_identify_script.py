"""scripts/identify.py end to end: mesh folders in, rankings (JSON) and scores (CSV) out, exit codes."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))
import _bootstrap  # noqa: E402,F401

from facerecon.core.face.synthetic import FaceExpression, random_identity, synthetic_face  # noqa: E402
from facerecon.core.geometry import rigid  # noqa: E402
from facerecon.core.registration.trim import FACE_P_RATE  # noqa: E402
from facerecon.evaluation.scanner import range_scan  # noqa: E402


def write_obj(path, v, f):
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """gallery/: 3 procedural people; probes/: person 1 smiling and person 2 neutral, re-scanned
    and moved by up to 2 deg / 2 mm."""
    root = tmp_path_factory.mktemp("identify")
    rng = np.random.default_rng(8)
    people = [random_identity(rng) for _ in range(3)]
    (root / "gallery").mkdir()
    (root / "probes").mkdir()
    for i, person in enumerate(people):
        face = synthetic_face(person, n_vertices=1200)
        write_obj(root / "gallery" / f"person{i}.obj", face.vertices, face.faces)
    for name, i, expression in (("a_smile.obj", 1, FaceExpression(smile=0.8)), ("b_neutral.obj", 2, None)):
        face = synthetic_face(people[i], expression, n_vertices=2000)
        moved = rigid.apply(face.vertices, rigid.random_rotation(rng, 2.0), rng.uniform(-2, 2, 3))
        write_obj(root / "probes" / name, *range_scan(moved, face.faces, spacing=4.0, noise=0.1, rng=rng))
    return root


def run(*args):
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "identify.py"), *map(str, args)],
                          capture_output=True, text=True)


def test_partial_icp_ranks_each_probe_and_writes_json_and_csv(folders, tmp_path):
    out = run("--gallery", folders / "gallery", "--probes", folders / "probes", "--p-rate", "0.4",
              "--max-iterations", "30", "--json", tmp_path / "r.json", "--csv", tmp_path / "s.csv")
    assert out.returncode == 0, out.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["method"] == "partial-icp" and report["p_rate"] == 0.4
    best = {p["probe"]: p["best"] for p in report["probes"]}
    assert best == {"a_smile.obj": "person1.obj", "b_neutral.obj": "person2.obj"}
    for p in report["probes"]:
        scores = [r["score"] for r in p["ranking"]]
        assert len(scores) == 3 and scores == sorted(scores) and p["seconds"] > 0
    assert report["timing_seconds"]["match"] > 0
    rows = list(csv.reader((tmp_path / "s.csv").open()))
    assert rows[0] == ["probe", "person0.obj", "person1.obj", "person2.obj"]
    assert [r[0] for r in rows[1:]] == ["a_smile.obj", "b_neutral.obj"]
    matrix = np.array([[float(x) for x in r[1:]] for r in rows[1:]])
    assert matrix.argmin(axis=1).tolist() == [1, 2]


def test_steer_reaches_partial_icp_and_is_recorded(folders, tmp_path):
    out = run("--gallery", folders / "gallery", "--probes", folders / "probes", "--p-rate", "auto",
              "--steer", "inliers", "--max-iterations", "30", "--json", tmp_path / "r.json")
    assert out.returncode == 0, out.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["p_rate"] == "auto" and report["steer"] == "inliers"
    assert {p["probe"]: p["best"] for p in report["probes"]} == {"a_smile.obj": "person1.obj",
                                                                 "b_neutral.obj": "person2.obj"}
    out = run("--gallery", folders / "gallery", "--probes", folders / "probes", "--steer", "all",
              "--json", tmp_path / "r.json")
    assert out.returncode == 2 and "--steer" in out.stderr and out.stderr.count("\n") == 1


def test_prepare_aligns_and_crops_scans_in_any_pose_first(folders, tmp_path):
    """Probes turned 30 deg and moved 80 mm: only after alignment do they land on their faces."""
    rng = np.random.default_rng(4)
    (tmp_path / "posed").mkdir()
    for name in ("a_smile.obj", "b_neutral.obj"):
        text = (folders / "probes" / name).read_text().splitlines()
        v = np.array([[float(x) for x in line.split()[1:]] for line in text if line.startswith("v ")])
        f = np.array([[int(x) - 1 for x in line.split()[1:]] for line in text if line.startswith("f ")])
        posed = rigid.apply(v, rigid.euler_xyz(10.0, 30.0, -5.0), rng.uniform(-80, 80, 3))
        write_obj(tmp_path / "posed" / name, posed, f)
    args = ["--gallery", folders / "gallery", "--probes", tmp_path / "posed", "--p-rate", "0.4",
            "--max-iterations", "30", "--json", tmp_path / "r.json"]
    out = run(*args, "--prepare", "align+crop")
    assert out.returncode == 0, out.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["prepare"] == "align+crop"
    assert {p["probe"]: p["best"] for p in report["probes"]} == {"a_smile.obj": "person1.obj",
                                                                 "b_neutral.obj": "person2.obj"}


def test_pca_method_runs_on_the_same_folders(folders, tmp_path):
    out = run("--gallery", folders / "gallery", "--probes", folders / "probes", "--method", "pca",
              "--json", tmp_path / "r.json")
    assert out.returncode == 0, out.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["pca"]["components"] == 4  # 5 faces -> at most 4 components
    assert all(len(p["ranking"]) == 3 for p in report["probes"])


def test_bad_arguments_and_folders_exit_2_with_one_line(folders, tmp_path):
    out = run("--gallery", folders / "gallery", "--probes", folders / "probes", "--p-rate", "1.5",
              "--json", tmp_path / "r.json")
    assert out.returncode == 2 and "(0, 1]" in out.stderr and out.stderr.count("\n") == 1
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "face.obj").write_text("v 0 0 0\nv 1 0 0\n")
    out = run("--gallery", tmp_path / "notes", "--probes", folders / "probes", "--json", tmp_path / "r.json")
    assert out.returncode == 2 and "face.obj" in out.stderr and out.stderr.count("\n") == 1
    (tmp_path / "empty").mkdir()
    out = run("--gallery", tmp_path / "empty", "--probes", folders / "probes", "--json", tmp_path / "r.json")
    assert out.returncode == 2 and "holds no mesh or point files" in out.stderr and out.stderr.count("\n") == 1
    out = run("--gallery", tmp_path / "nowhere", "--probes", folders / "probes", "--json", tmp_path / "r.json")
    assert out.returncode == 2 and "no such folder" in out.stderr
    assert not (tmp_path / "r.json").exists()


def test_each_match_has_its_status_and_a_plane_probe_is_flagged_not_a_face(folders, tmp_path):
    from facerecon.core.face.synthetic import plane_mesh

    probes = tmp_path / "probes"
    probes.mkdir()
    write_obj(probes / "plane.obj", *plane_mesh(n=25, z=-20))
    (probes / "smile.obj").write_text((folders / "probes" / "a_smile.obj").read_text())
    out = run("--gallery", folders / "gallery", "--probes", probes, "--max-iterations", "30",
              "--json", tmp_path / "r.json", "--csv", tmp_path / "s.csv")
    assert out.returncode == 2
    assert out.stderr.startswith("plane.obj: overlaps no gallery face") and (tmp_path / "s.csv").exists()
    report = {p["probe"]: p for p in json.loads((tmp_path / "r.json").read_text())["probes"]}
    assert report["plane.obj"]["not_a_face"] and not report["smile.obj"]["not_a_face"]
    assert report["smile.obj"]["best"] == "person1.obj"
    for entry in report["smile.obj"]["ranking"]:
        assert entry["status"] in ("converged", "max_iterations", "no_overlap")
        assert entry["kept_share"] == pytest.approx(FACE_P_RATE, abs=0.01)  # the default --p-rate
        assert 0 <= entry["overlap"] <= 1
    assert report["smile.obj"]["ranking"][0]["overlap"] > 0.5 > report["plane.obj"]["max_overlap"]


def test_unwritable_outputs_are_refused_before_any_work(folders, tmp_path):
    (tmp_path / "file").write_text("x")
    out = run("--gallery", folders / "gallery", "--probes", folders / "probes", "--json", tmp_path / "r.json",
              "--csv", tmp_path / "file" / "s.csv")
    assert out.returncode == 2 and "--csv" in out.stderr and not (tmp_path / "r.json").exists()
