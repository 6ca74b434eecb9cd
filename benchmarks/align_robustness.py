"""Alignment robustness on 200 simulated raw scans: nose-tip and symmetry-normal errors.

Each case (``evaluation.align_eval``): a procedural, ICT or Surrey face (the models when
``../shared/data`` is present) with a random identity and expression (neutral, smile, surprise,
sad at 0.5-1.0), a head around it (neck, shoulders, hair cap, ears), a random pose (yaw +-45,
pitch +-30, roll +-30 degrees, +-200 mm), range-scanned at 2 mm with 0.1-0.4 mm noise, 0-3 holes
of 6 mm and 0.3 % spikes. Goals: nose tip within 2 mm median and 4 mm at the 95th percentile,
plane normal within 1.5 degrees median, no case beyond 10 mm (a refusal counts as beyond).

    python benchmarks/align_robustness.py [--cases 200] [--seed 1] [--json benchmarks/out/align_robustness.json]
"""

import sys, os; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import argparse
import time
from pathlib import Path

import numpy as np

import _cli
from facerecon.evaluation import align_eval
from facerecon.evaluation.face_model import load_face_model

OUT = Path(__file__).resolve().parent / "out"
MODELS = {"ict": _bootstrap.SHARED_DATA / "ict_face_model" / "ict_face_model.npz",
          "surrey": _bootstrap.SHARED_DATA / "surrey_face_model" / "sfm_shape_3448.npz"}


def table(evaluation, sources) -> list[str]:
    rows = [f"{'source':10} {'cases':>5} {'refused':>7} {'tip med':>8} {'tip p95':>8} {'tip max':>8} "
            f"{'>10mm':>5} {'normal med':>10} {'normal p95':>10} {'s/case':>7}"]
    src = np.array(evaluation.sources)
    for name in list(sources) + ["all"]:
        m = np.ones(len(src), bool) if name == "all" else src == name
        t, n = evaluation.tip_errors[m], evaluation.normal_errors[m]
        rows.append(
            f"{name:10} {m.sum():5d} {evaluation.failed[m].sum():7d} {np.median(t):8.2f} {np.percentile(t, 95):8.2f} "
            f"{np.max(t):8.2f} {(t > 10).sum():5d} {np.median(n):10.2f} {np.percentile(n, 95):10.2f} "
            f"{np.median(evaluation.seconds[m]):7.2f}")
    return rows


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=int, default=200)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--json", default=str(OUT / "align_robustness.json"))
    args = p.parse_args()
    models = {k: load_face_model(path) for k, path in MODELS.items() if path.exists()}
    sources = ("synthetic",) + tuple(models)
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    cases = align_eval.make_cases(args.cases, rng, sources, models)
    made = time.perf_counter() - t0
    evaluation = align_eval.evaluate(cases)
    print(f"{args.cases} cases from {', '.join(sources)} (made in {made:.0f} s; seed {args.seed})")
    print("errors: nose tip mm, plane normal degrees (a refused case counts as inf / 180)")
    for row in table(evaluation, sources):
        print(row)
    bad = np.flatnonzero((evaluation.tip_errors > 4.0) | (evaluation.normal_errors > 3.0))
    for i in bad:
        c = cases[i]
        print(f"  case {i:3d} {c.source:9} {c.expression:8} yaw {c.pose_deg[0]:+4.0f} pitch {c.pose_deg[1]:+4.0f} "
              f"roll {c.pose_deg[2]:+4.0f}: tip {evaluation.tip_errors[i]:.1f} mm, normal "
              f"{evaluation.normal_errors[i]:.1f} deg {evaluation.messages[i][:90]}")
    _cli.write_json(args.json, {
        "summary": evaluation.summary(),
        "cases": [{"source": c.source, "expression": c.expression, "pose_deg": c.pose_deg,
                   "tip_error_mm": float(evaluation.tip_errors[i]), "normal_error_deg": float(evaluation.normal_errors[i]),
                   "seconds": float(evaluation.seconds[i]), "message": evaluation.messages[i]}
                  for i, c in enumerate(cases)],
    })


if __name__ == "__main__":
    main()
