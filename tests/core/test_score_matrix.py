"""The on-disk all-vs-all matrix: blocks, atomic resumable writes, and values equal to Matcher.scores;
on a Dask LocalCluster (one per module): a killed worker and a stopped run change nothing."""

import os
import signal

import numpy as np
import pytest

from facerecon.core.face.synthetic import FaceExpression, random_identity, synthetic_face
from facerecon.core.geometry import rigid
from facerecon.core.recognition.recognition import Gallery, Matcher, Scoring
from facerecon.core.recognition.score_matrix import (MatrixSpec, MatrixStore, auto_block,
                                                     compute_block, fingerprint, load_prepared, save_prepared)

P_RATE = 0.8
OPTIONS = {"max_iterations": 15}


def _faces(n=6, vertices=300):
    """Three procedural people, neutral and smiling, each moved by up to 2 deg / 2 mm."""
    rng = np.random.default_rng(3)
    people = [random_identity(rng) for _ in range(n // 2)]
    out = []
    for k in range(n):
        face = synthetic_face(people[k // 2], FaceExpression(smile=0.7) if k % 2 else None, n_vertices=vertices)
        r, t = rigid.random_rotation(rng, 2.0), rng.uniform(-2, 2, 3)
        out.append((rigid.apply(face.vertices, r, t), face.faces))
    return out


@pytest.fixture(scope="module")
def prepared(tmp_path_factory):
    root = tmp_path_factory.mktemp("prepared")
    return [save_prepared(root / f"f{k}.npz", v, f) for k, (v, f) in enumerate(_faces())]


@pytest.fixture(scope="module")
def reference(prepared):
    """The in-process matrix of ``Matcher.scores`` on the same prepared faces."""
    meshes = [load_prepared(p) for p in prepared]
    with Matcher(Gallery(meshes), icp_options=OPTIONS) as m:
        return m.scores([v for v, _ in meshes], [Scoring(P_RATE)])[0]


def _store(folder, prepared, block=2):
    rel = tuple(os.path.relpath(p, folder) for p in prepared)
    spec = MatrixSpec(rel, rel, P_RATE, OPTIONS, block, fingerprint(prepared))
    return MatrixStore(folder, spec)


def test_blocks_cover_the_matrix_once_and_auto_blocks_stay_few(tmp_path, prepared):
    store = _store(tmp_path / "m", prepared, block=4)
    cover = np.zeros((6, 6), int)
    for b in store.blocks():
        r0, r1, c0, c1 = store.ranges(*b)
        cover[r0:r1, c0:c1] += 1
    assert store.spec.grid == (2, 2) and (cover == 1).all()
    assert auto_block(4007, 4007, 100) == 100  # 41 x 41 = 1,681 tasks
    assert auto_block(30, 30, 2) == 6 and auto_block(3, 3, 8) == 1  # 25 tasks for 2 workers


def test_blocks_in_a_loop_give_matcher_scores_exactly(tmp_path, prepared, reference):
    store = _store(tmp_path / "m", prepared, block=4)  # 2 x 2 blocks, the last ones partial
    assert store.spec.grid == (2, 2) and len(store.missing()) == 4
    for bi, bj in store.missing():
        r0, r1, c0, c1 = store.ranges(bi, bj)
        store.write(bi, bj, *compute_block(store.folder, r0, r1, c0, c1, P_RATE, OPTIONS))
    assert store.complete
    np.testing.assert_array_equal(store.scores, reference)
    assert (store.status >= 0).all() and np.all((store.kept > 0) & (store.kept <= 1))
    # the same person ranks first for every face (other than the face itself)
    off = np.where(np.eye(6, dtype=bool), np.inf, reference)
    assert (np.argmin(off, axis=1) // 2 == np.arange(6) // 2).all()


def test_a_reopened_store_keeps_finished_blocks_and_refuses_another_run(tmp_path, prepared):
    store = _store(tmp_path / "m", prepared)
    r0, r1, c0, c1 = store.ranges(1, 2)
    store.write(1, 2, np.full((2, 2), 7.0), np.zeros((2, 2), np.int8), np.ones((2, 2)))
    del store
    again = _store(tmp_path / "m", prepared)
    assert (1, 2) not in again.missing() and len(again.missing()) == 8
    assert (again.scores[r0:r1, c0:c1] == 7.0).all() and np.isnan(again.scores[0, 0])
    with pytest.raises(ValueError, match="another run.*block"):
        _store(tmp_path / "m", prepared, block=3)


# --- on Dask --------------------------------------------------------------------------------------

distributed = pytest.importorskip("distributed")
import _dask_blocks  # noqa: E402  (scripts/ is on sys.path, tests/conftest.py)


@pytest.fixture(scope="module")
def client():
    """Two worker processes (a worker can be killed), shared by the module's tests."""
    with _dask_blocks.local_cluster(2) as cluster, distributed.Client(cluster) as c:
        yield c


def test_two_workers_give_matcher_scores_exactly(tmp_path, prepared, reference, client):
    store = _store(tmp_path / "m", prepared)
    stats = _dask_blocks.run_blocks(client, store, P_RATE, OPTIONS, progress=False)
    assert (stats.blocks_total, stats.blocks_resumed, stats.blocks_computed, stats.workers) == (9, 0, 9, 2)
    np.testing.assert_array_equal(np.load(tmp_path / "m" / "scores.npy"), reference)


def test_a_killed_worker_leaves_the_matrix_unchanged(tmp_path, prepared, reference, client):
    store = _store(tmp_path / "m", prepared, block=1)  # 36 blocks
    pids = client.run(os.getpid)
    killed = []

    def kill_one(bi, bj, futures):
        if not killed:  # after the first block: kill the worker busy with the most blocks
            busy = max(client.processing().items(), key=lambda kv: len(kv[1]))[0]
            os.kill(pids[busy], signal.SIGKILL)
            killed.append(busy)

    stats = _dask_blocks.run_blocks(client, store, P_RATE, OPTIONS, progress=False, on_block=kill_one)
    assert killed and stats.blocks_computed == 36 and store.complete
    np.testing.assert_array_equal(store.scores, reference)
    client.wait_for_workers(2, timeout=60)  # the nanny restarts it for the next test


class Stop(Exception):
    pass


def test_a_stopped_run_resumes_and_recomputes_at_most_the_blocks_in_flight(tmp_path, prepared, reference, client):
    store = _store(tmp_path / "m", prepared, block=1)
    in_flight = []

    def stop(bi, bj, futures):
        if len(store.blocks()) - len(futures) == 5:  # 5 blocks stored: the run dies here, others running
            started = _processing_or_done(client)
            in_flight.append(sum(f.key in started for f in futures.values()))
            raise Stop

    with pytest.raises(Stop):
        _dask_blocks.run_blocks(client, store, P_RATE, OPTIONS, progress=False, on_block=stop)
    assert int(store.done.sum()) == 5
    store = _store(tmp_path / "m", prepared, block=1)
    stats = _dask_blocks.run_blocks(client, store, P_RATE, OPTIONS, progress=False)
    # no stored block is computed again: the work lost is the blocks started and not stored at the stop
    assert (stats.blocks_resumed, stats.blocks_computed) == (5, 31) and in_flight[0] >= 1
    np.testing.assert_array_equal(store.scores, reference)


def _processing_or_done(client):
    """Keys that a worker is running or has finished (the work a stop throws away)."""
    keys = {k for keys in client.processing().values() for k in keys}
    keys |= {k for keys in client.has_what().values() for k in keys}
    return keys


def test_workers_that_cannot_read_the_store_are_a_clear_error(tmp_path, prepared, client):
    store = _store(tmp_path / "m", prepared)
    moved = prepared[0].with_suffix(".away")
    prepared[0].rename(moved)
    try:
        with pytest.raises(ValueError, match="cannot score blocks.*not readable"):
            _dask_blocks.run_blocks(client, store, P_RATE, OPTIONS, progress=False)
    finally:
        moved.rename(prepared[0])
    assert int(store.done.sum()) == 0


def test_dask_is_a_scripts_extra_neither_imported_by_core_or_the_addon_nor_bundled():
    import ast
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    extra = {"dask", "distributed", "tqdm"}
    for path in list((root / "core").rglob("*.py")) + list((root / "facerecon_addon").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else []
            assert not {n.split(".")[0] for n in names} & extra, path
    sys.path.insert(0, str(root / "scripts"))
    import build_extension

    for line in build_extension.LINES:
        pins = line.requirements.read_text()
        assert "dask==" in pins and "distributed==" in pins  # make test installs them on both lines
        assert set(build_extension.pinned_versions(line.requirements)) == set(build_extension.BUNDLED)
