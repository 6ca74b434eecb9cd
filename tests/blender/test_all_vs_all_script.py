"""scripts/all_vs_all.py end to end: mesh files in, the matrix (memory-mapped .npy) and its evaluation
out; Ctrl-C and a rerun resume from the stored blocks; bad input exits 2 with one line."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "all_vs_all.py"
sys.path.insert(0, str(ROOT / "scripts"))
import _bootstrap  # noqa: E402,F401

from facerecon.core.face.synthetic import FaceExpression, random_identity, synthetic_face  # noqa: E402
from facerecon.core.geometry import rigid  # noqa: E402
from facerecon.core.recognition.recognition import Gallery, Matcher, Scoring  # noqa: E402
from facerecon.core.recognition.score_matrix import load_prepared  # noqa: E402

pytest.importorskip("distributed")
ARGS = ["--p-rate", "0.8", "--max-iterations", "15", "--workers", "1", "--no-progress"]


def write_obj(path, v, f):
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    """Three procedural people, a neutral and a smiling scan each, moved by up to 2 deg / 2 mm."""
    folder = tmp_path_factory.mktemp("avv") / "scans"
    folder.mkdir()
    rng = np.random.default_rng(11)
    for k in range(3):
        person = random_identity(rng)
        for expression, strength in (("neutral", 0.0), ("smile", 0.7)):
            face = synthetic_face(person, FaceExpression(smile=strength), n_vertices=300)
            r, t = rigid.random_rotation(rng, 2.0), rng.uniform(-2, 2, 3)
            write_obj(folder / f"p{k}_{expression}_1.obj", rigid.apply(face.vertices, r, t), face.faces)
    return folder


def run(*args, **kwargs):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True, text=True,
                          timeout=300, **kwargs)


def test_the_matrix_is_matcher_scores_and_is_evaluated(scans, tmp_path):
    out = run("--scans", scans, "--out", tmp_path / "out", "--json", tmp_path / "r.json", "--plot",
              tmp_path / "r.png", "--block", "2", *ARGS)
    assert out.returncode == 0, out.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["comparisons"] == 36 and report["blocks"] == {"total": 9, "resumed": 0, "computed": 9}
    scores = np.load(report["files"]["scores.npy"], mmap_mode="r")
    prepared = [load_prepared(p) for p in sorted((tmp_path / "out" / "prepared").glob("*.npz"))]
    with Matcher(Gallery(prepared), icp_options={"max_iterations": 15}) as m:
        np.testing.assert_array_equal(scores, m.scores([v for v, _ in prepared], [Scoring(0.8)])[0])
    full = report["evaluation"]["all"]
    assert full["rank1"] == 1.0 and full["probes"] == 3 and full["genuine_trials"] == 6
    assert set(report["evaluation"]) == {"all", "neutral-vs-neutral", "neutral-vs-expression"}
    assert (tmp_path / "r.png").stat().st_size > 1000
    # a second run finds every block stored and every scan prepared
    again = run("--scans", scans, "--out", tmp_path / "out", "--json", tmp_path / "r2.json", "--block", "2", *ARGS)
    assert again.returncode == 0, again.stderr
    report2 = json.loads((tmp_path / "r2.json").read_text())
    assert report2["blocks"]["computed"] == 0 and report2["scans_prepared_now"] == 0


def test_ctrl_c_then_the_same_command_resumes_from_the_stored_blocks(scans, tmp_path):
    args = ["--scans", scans, "--out", tmp_path / "out", "--json", tmp_path / "r.json", "--block", "1", *ARGS]
    proc = subprocess.Popen([sys.executable, str(SCRIPT), *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    done_file = tmp_path / "out" / "matrix" / "done.npy"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if done_file.exists() and np.load(done_file).sum() >= 3:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    stored = int(np.load(done_file).sum())
    assert 3 <= stored < 36 and "run the same command again to resume" in err
    out = run(*args)
    assert out.returncode == 0, out.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["blocks"] == {"total": 36, "resumed": stored, "computed": 36 - stored}
    clean = run("--scans", scans, "--out", tmp_path / "clean", "--json", tmp_path / "c.json", "--block", "1", *ARGS)
    assert clean.returncode == 0, clean.stderr
    np.testing.assert_array_equal(np.load(tmp_path / "out" / "matrix" / "scores.npy"),
                                  np.load(tmp_path / "clean" / "matrix" / "scores.npy"))


@pytest.mark.parametrize("extra, message", [
    (["--p-rate", "2"], "--p-rate"),
    (["--block", "0"], "--block must be >= 1"),
    (["--scans", "/nonexistent"], "no such folder"),
    (["--plot", "x.jpg"], "must end in .png"),
])
def test_bad_input_exits_2_with_one_line(scans, tmp_path, extra, message):
    args = ["--scans", scans, "--out", tmp_path / "out", "--json", tmp_path / "r.json", *ARGS, *extra]
    out = run(*args, cwd=tmp_path)
    assert out.returncode == 2 and message in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr


def test_a_generated_frgc_like_set_is_scored_with_its_labels(ict_model_path, tmp_path):
    made = subprocess.run([sys.executable, str(ROOT / "scripts" / "frgc_like_set.py"), "--model", str(ict_model_path),
                           "--scans", "8", "--vertices", "400", "--out", str(tmp_path / "set")],
                          capture_output=True, text=True, timeout=300)
    assert made.returncode == 0, made.stderr
    names = sorted(p.name for p in (tmp_path / "set").glob("*.ply"))
    assert names[:4] == ["s00_neutral_1.ply", "s00_neutral_2.ply", "s00_smile_1.ply", "s00_surprise_1.ply"]
    assert len(names) == 8
    out = run("--scans", tmp_path / "set", "--labels", tmp_path / "set" / "labels.csv", "--out", tmp_path / "out",
              "--json", tmp_path / "r.json", *ARGS)
    assert out.returncode == 0, out.stderr
    ev = json.loads((tmp_path / "r.json").read_text())["evaluation"]
    # gallery: each subject's first neutral scan; probes: the second neutral / the smile and surprise scans
    assert (ev["neutral-vs-neutral"]["probes"], ev["neutral-vs-expression"]["probes"]) == (2, 4)
    assert ev["all"]["genuine_trials"] == 2 * 4 * 3 and ev["all"]["rank1"] >= 0.5


def test_an_existing_cluster_given_by_its_scheduler_address_computes_the_same_matrix(scans, tmp_path):
    import distributed
    import _dask_blocks

    clean = run("--scans", scans, "--out", tmp_path / "local", "--json", tmp_path / "l.json", *ARGS)
    assert clean.returncode == 0, clean.stderr
    with _dask_blocks.local_cluster(1) as cluster, distributed.Client(cluster):
        out = run("--scans", scans, "--out", tmp_path / "remote", "--json", tmp_path / "r.json",
                  "--scheduler", cluster.scheduler_address, *ARGS)
    assert out.returncode == 0, out.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["scheduler"] == cluster.scheduler_address and report["workers"] == 1
    np.testing.assert_array_equal(np.load(tmp_path / "remote" / "matrix" / "scores.npy"),
                                  np.load(tmp_path / "local" / "matrix" / "scores.npy"))
