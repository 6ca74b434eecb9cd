"""Alignment reproducibility: the same nose tip and plane whatever the vertex order, a 0.01 mm jitter
and the BLAS thread count.

The cases are the hard ones of ``evaluation.align_eval``: simulated raw scans of faces turned at least
``--min-yaw`` degrees away (the far cheek and the underside of the nose hidden), where more than one
symmetry plane passes the face checks. Each case is aligned as generated, with its vertices and
triangles shuffled (two permutations), with 0.01 mm Gaussian jitter, and in child processes run with
``OPENBLAS_NUM_THREADS=1`` and ``=2``. The table gives, per case, the largest distance of any variant's
nose tip from the first run's and the largest angle between their planes (goal: 0.5 mm, 0.2 degrees),
and the first run's errors against the truth.

    python benchmarks/align_reproducibility.py [--cases 6] [--seed 1] [--min-yaw 35]
"""

import sys, os; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import argparse
import json
import subprocess

import numpy as np

from facerecon.core.face.align import align_face
from facerecon.core.face.symmetry import plane_angle_deg
from facerecon.evaluation import align_eval
from facerecon.evaluation.face_model import load_face_model

MODELS = {"ict": _bootstrap.SHARED_DATA / "ict_face_model" / "ict_face_model.npz",
          "surrey": _bootstrap.SHARED_DATA / "surrey_face_model" / "sfm_shape_3448.npz"}


def hard_cases(count: int, seed: int, min_yaw: float):
    """``count`` cases turned at least ``min_yaw`` degrees, from consecutive generator seeds."""
    models = {k: load_face_model(p) for k, p in MODELS.items() if p.exists()}
    sources = ["synthetic"] + sorted(models)
    cases, k = [], 0
    while len(cases) < count:
        case = align_eval.make_case(np.random.default_rng([seed, k]), sources[k % len(sources)], models)
        if abs(case.pose_deg[0]) >= min_yaw:
            cases.append(case)
        k += 1
    return cases


def shuffled(vertices, faces, rng):
    """The same mesh with its vertices and triangles in another order."""
    perm = rng.permutation(len(vertices))
    inverse = np.empty_like(perm)
    inverse[perm] = np.arange(len(perm))
    return vertices[perm], inverse[faces][rng.permutation(len(faces))]


def variants(case):
    """(name, vertices, faces) of every in-process variant of a case."""
    yield "as made", case.vertices, case.faces
    for k in (1, 2):
        yield f"shuffle {k}", *shuffled(case.vertices, case.faces, np.random.default_rng(k))
    yield "jitter", case.vertices + np.random.default_rng(9).normal(0.0, 0.01, case.vertices.shape), case.faces


def _result(v, f):
    try:
        a = align_face(v, f)
    except ValueError as exc:
        return {"refused": str(exc)}
    return {"tip": a.nose_tip.tolist(), "normal": a.plane_normal.tolist()}


def _child(args):
    """Align the cases as made (run with a given OPENBLAS_NUM_THREADS) and print JSON."""
    cases = hard_cases(args.cases, args.seed, args.min_yaw)
    print(json.dumps([_result(c.vertices, c.faces) for c in cases]))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=int, default=6)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--min-yaw", type=float, default=35.0)
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        return _child(args)
    cases = hard_cases(args.cases, args.seed, args.min_yaw)
    runs = [{name: _result(v, f) for name, v, f in variants(c)} for c in cases]
    for threads in ("1", "2"):
        out = subprocess.run([sys.executable, __file__, "--child", "--cases", str(args.cases), "--seed",
                              str(args.seed), "--min-yaw", str(args.min_yaw)], check=True, capture_output=True,
                             text=True, env={**os.environ, "OPENBLAS_NUM_THREADS": threads}).stdout
        for run, res in zip(runs, json.loads(out.strip().splitlines()[-1])):
            run[f"threads {threads}"] = res
    print(f"{len(cases)} cases turned >= {args.min_yaw:.0f} degrees (seed {args.seed}); variants: "
          f"{', '.join(runs[0])}")
    print(f"{'case':>4} {'source':9} {'yaw':>4} {'pitch':>5} {'roll':>5} {'tip err':>8} {'plane err':>9} "
          f"{'tip spread':>10} {'plane spread':>12} {'refused':>7}")
    worst_tip = worst_plane = 0.0
    for i, (case, run) in enumerate(zip(cases, runs)):
        first = run["as made"]
        refused = sum("refused" in r for r in run.values())
        if "refused" in first:
            print(f"{i:4d} {case.source:9} refused as made: {first['refused']}")
            continue
        ok = [r for r in run.values() if "refused" not in r]
        tip = max(np.linalg.norm(np.subtract(r["tip"], first["tip"])) for r in ok)
        plane = max(plane_angle_deg(r["normal"], first["normal"]) for r in ok)
        worst_tip, worst_plane = max(worst_tip, tip), max(worst_plane, plane)
        yaw, pitch, roll = case.pose_deg
        print(f"{i:4d} {case.source:9} {yaw:+4.0f} {pitch:+5.0f} {roll:+5.0f} "
              f"{np.linalg.norm(np.subtract(first['tip'], case.nose_tip)):8.2f} "
              f"{plane_angle_deg(first['normal'], case.normal):9.2f} {tip:10.3f} {plane:12.3f} {refused:7d}")
    print(f"largest spread: tip {worst_tip:.3f} mm, plane {worst_plane:.3f} degrees (goal 0.5 mm, 0.2 degrees)")


if __name__ == "__main__":
    main()
