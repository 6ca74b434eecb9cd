"""Alignment does not depend on the machine: the same frame, nose tip and plane for a shuffled vertex
order (bit for bit), a 0.01 mm jitter and another BLAS thread count, on faces turned far enough away
that more than one symmetry plane passes the face checks (``benchmarks/align_reproducibility.py``
prints the table for more cases)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from facerecon.core.face.align import align_face
from facerecon.core.face.symmetry import plane_angle_deg
from facerecon.evaluation import align_eval
from facerecon.evaluation.face_model import load_face_model

ROOT = Path(__file__).resolve().parents[2]
# (generator seed, source, tip mm, plane degrees), both held to the goal of 0.5 mm and 0.2 degrees: an
# ICT face at yaw 43, pitch 13, roll 23 degrees whose plane choice once depended on the CPU (13 mm off on
# some machines); and a Surrey face at yaw -39, pitch -17 whose far half is mostly hidden, where a
# 0.01 mm jitter moved the plane by 0.3-0.5 degrees while it came from mirror registration of a point
# sample (the jitter changes the sample); fitted to every vertex, by 0.01 degrees
CASES = {"ict-yaw43": (27, "ict", 0.5, 0.2), "surrey-yaw39": ([1, 8], "surrey", 0.5, 0.2)}


def _case(name, paths):
    seed, source = CASES[name][:2]
    return align_eval.make_case(np.random.default_rng(seed), source, {source: load_face_model(paths[source])})


def _shuffled(vertices, faces, rng):
    perm = rng.permutation(len(vertices))
    inverse = np.empty_like(perm)
    inverse[perm] = np.arange(len(perm))
    return vertices[perm], inverse[faces][rng.permutation(len(faces))]


def _in_child(name, paths, threads):
    """Tip and plane normal of the case aligned in a fresh process with OPENBLAS_NUM_THREADS set."""
    code = (
        "import sys, json, numpy as np; sys.path.insert(0, sys.argv[1]); import _bootstrap\n"
        "from tests.core.test_align_reproducible import _case\n"
        "from facerecon.core.face.align import align_face\n"
        "c = _case(sys.argv[2], json.loads(sys.argv[3])); a = align_face(c.vertices, c.faces)\n"
        "print(json.dumps([a.nose_tip.tolist(), a.plane_normal.tolist()]))\n"
    )
    env = {**os.environ, "OPENBLAS_NUM_THREADS": str(threads), "PYTHONPATH": str(ROOT.parent)}
    out = subprocess.run([sys.executable, "-c", code, str(ROOT / "scripts"), name,
                          json.dumps({k: str(v) for k, v in paths.items()})],
                         capture_output=True, text=True, env=env, cwd=ROOT, check=True)
    tip, normal = json.loads(out.stdout.strip().splitlines()[-1])
    return np.array(tip), np.array(normal)


@pytest.fixture(scope="module")
def model_paths(ict_model_path, surrey_model_path):
    return {"ict": ict_model_path, "surrey": surrey_model_path}


@pytest.mark.parametrize("name", sorted(CASES))
def test_alignment_is_the_same_for_any_vertex_order_jitter_and_thread_count(name, model_paths):
    case = _case(name, model_paths)
    first = align_face(case.vertices, case.faces)
    assert np.linalg.norm(first.nose_tip - case.nose_tip) < 5.0  # the right face, not only a stable answer
    assert plane_angle_deg(first.plane_normal, case.normal) < 2.0
    runs = {
        "shuffled": align_face(*_shuffled(case.vertices, case.faces, np.random.default_rng(1))),
        "jittered": align_face(case.vertices + np.random.default_rng(2).normal(0, 0.01, case.vertices.shape),
                               case.faces),
    }
    # the mesh is aligned in canonical order: a renumbered one gives the same frame and landmarks bit for
    # bit (up to 0.04 mm of tip and 0.02 degrees of plane apart on these cases before)
    for key in ("rotation", "translation", "nose_tip", "nose_base", "plane_normal", "profile"):
        np.testing.assert_array_equal(getattr(runs["shuffled"], key), getattr(first, key), err_msg=key)
    found = {k: (a.nose_tip, a.plane_normal) for k, a in runs.items()}
    found["1 BLAS thread"] = _in_child(name, model_paths, 1)
    tip_mm, plane_deg = CASES[name][2:]
    for variant, (tip, normal) in found.items():
        assert np.linalg.norm(tip - first.nose_tip) < tip_mm, variant
        assert plane_angle_deg(normal, first.plane_normal) < plane_deg, variant
