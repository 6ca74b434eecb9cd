"""Identify every probe mesh against a gallery of mesh files, headless.

    python scripts/identify.py --gallery DIR --probes DIR [--method partial-icp|icp|pca]
        [--p-rate P|auto] [--prepare none|align|align+crop] [--vertices N] [--workers N] [--prune]
        [--step point_to_plane|point_to_point] [--steer kept|inliers] [--max-iterations N] --json OUT.json
        [--csv SCORES.csv]

Each mesh file (.ply/.obj/.stl, millimetres) of ``--gallery`` is enrolled, and each of ``--probes``
is ranked against all of them. Methods: ``partial-icp`` (E of partial ICP with ``--p-rate``, the
probe's points matched onto the gallery surface), ``icp`` (the same with every pair, p = 1) and
``pca`` (the paper's depth-image PCA baseline; its 40 components are fitted on gallery and probe
faces together, which uses no labels). ``--prepare`` brings raw scans into the canonical frame
(``align``) and cuts the face out (``align+crop``) first; with ``none`` the files must already be
aligned and cropped; ``align+crop`` also simplifies each face to about ``--vertices`` (2,000, as the
paper does). ``--prune`` ranks in three stages for large galleries (a depth-image prefilter
on all, depth-image registration on the best 15 %, the full match on the best few; ``core.recognition.recognition.Pruning``):
each ranking entry then says which stage scored it.

The JSON holds, per probe file, the gallery files ranked best first with their scores, and the
time of each step; ``--csv`` writes the probe x gallery score matrix. With ICP, every fully matched
entry also has the run's ``status`` (converged / max_iterations / no_overlap), ``kept_share`` (of
the pairs) and ``overlap`` (share of probe points within 2 mm of that face at the final pose); a
probe that overlaps no gallery face (``core.recognition.recognition.Ranking.not_a_face``: a sphere, a plane) is
flagged ``not_a_face`` in the JSON and on stderr, and the script exits 2 after writing its files.
"""

import sys, os; sys.path.insert(0, os.path.dirname(os.path.abspath(__file__))); import _bootstrap  # noqa

import csv
import sys
import time

import numpy as np

import _cli
import _meshdir

from facerecon.core.recognition.recognition import (MIN_FACE_OVERLAP, OVERLAP_MM, PREPARE_MODES, PREPARE_VERTICES,
                                                    Pruning, Scoring, prepare_face)
from facerecon.core.registration.icp import STEER
from facerecon.core.registration.trim import FACE_P_RATE, check_p_rate

METHODS = ("partial-icp", "icp", "pca")
STAGE_NAMES = ("prefilter", "registered", "full")  # core.recognition.recognition PREFILTER, REGISTERED, FULL


def parse_args(argv):
    p = _cli.ArgumentParser(description="Rank a gallery of face meshes for every probe mesh.")
    p.add_argument("--gallery", required=True, help="folder of enrolled face meshes")
    p.add_argument("--probes", required=True, help="folder of probe face meshes")
    p.add_argument("--method", choices=METHODS, default="partial-icp")
    p.add_argument("--p-rate", default=str(FACE_P_RATE),
                   help="kept fraction of pairs in (0, 1], or 'auto' (default %(default)s, core.registration.trim)")
    p.add_argument("--prepare", choices=PREPARE_MODES, default="none",
                   help="align (and crop) every mesh first (default: none, the meshes are prepared)")
    p.add_argument("--vertices", type=int, default=PREPARE_VERTICES,
                   help=f"with --prepare align+crop, simplify each face to about this many vertices "
                        f"(default {PREPARE_VERTICES}, as the paper; 0 keeps the scanner's resolution)")
    p.add_argument("--workers", type=int, default=1, help="processes for matching (default 1)")
    p.add_argument("--prune", action="store_true", help="three-stage ranking for large galleries (prefilter, registered, full)")
    p.add_argument("--step", choices=("point_to_plane", "point_to_point"), default="point_to_plane")
    p.add_argument("--steer", choices=STEER, default="kept",
                   help="the pairs that steer ICP's steps: the kept ones (default; faces that may differ in expression) "
                        "or every pair within their noise (rigid scans)")
    p.add_argument("--max-iterations", type=int, default=50)
    p.add_argument("--json", required=True, help="write the rankings here")
    p.add_argument("--csv", help="also write the probe x gallery score matrix here")
    args = p.parse_args(argv)
    try:
        args.p_rate = 1.0 if args.method == "icp" else check_p_rate(args.p_rate, "--p-rate")
    except ValueError as exc:
        p.error(str(exc))
    if args.vertices < 0 or 0 < args.vertices < 100:
        p.error(f"--vertices must be 0 (keep all) or at least 100, got {args.vertices}")
    if args.workers < 1:
        p.error(f"--workers must be >= 1, got {args.workers}")
    if args.max_iterations < 1:
        p.error(f"--max-iterations must be >= 1, got {args.max_iterations}")
    return args


def _load(folder, what, prepare, vertices):
    files = _meshdir.mesh_files(folder, what)
    meshes = []
    for path, (v, f) in zip(files, _meshdir.read_meshes(files)):
        try:
            meshes.append(prepare_face(v, f, prepare, vertices))
        except ValueError as exc:
            raise ValueError(f"{path.name}: {exc}") from None
    return files, meshes


def _pca_scores(gallery, probes):
    from facerecon.core.recognition.pca_baseline import depth_features, fit_pca, pca_scores

    features = depth_features(gallery + probes)
    pca = fit_pca(features.vectors)
    g = len(gallery)
    return pca_scores(pca, features.vectors[g:], features.vectors[:g]), {
        "components": int(pca.components.shape[0]), "energy": pca.energy,
        "coverage_min": float(features.coverage.min())}


def _icp_rankings(args, gallery, probes):
    from facerecon.core.recognition.recognition import Gallery, Matcher

    scoring = Scoring(args.p_rate)
    pruning = Pruning() if args.prune else None
    options = {"step": args.step, "steer": args.steer, "max_iterations": args.max_iterations}
    with Matcher(Gallery(gallery), workers=args.workers, icp_options=options) as matcher:
        return [matcher.rank(p[0], scoring, pruning) for p in probes]


def main(argv):
    args = parse_args(argv)
    _cli.check_output(args.json, "--json")  # before any work
    _cli.check_output(args.csv, "--csv")
    t0 = time.perf_counter()
    gallery_files, gallery = _load(args.gallery, "gallery", args.prepare, args.vertices)
    probe_files, probes = _load(args.probes, "probes", args.prepare, args.vertices)
    t_read = time.perf_counter() - t0

    t0 = time.perf_counter()
    extra = {}
    rankings = None
    if args.method == "pca":
        scores, extra = _pca_scores(gallery, probes)
        per_probe = [None] * len(probes)
        orders = [np.argsort(row, kind="stable") for row in scores]
        stages = [None] * len(probes)
    else:
        rankings = _icp_rankings(args, gallery, probes)
        scores = np.array([r.scores for r in rankings])
        per_probe = [r.seconds for r in rankings]
        orders = [r.order for r in rankings]
        stages = [r.stage if args.prune else None for r in rankings]
    t_match = time.perf_counter() - t0

    names = [f.name for f in gallery_files]
    results, not_faces = [], []
    for i, path in enumerate(probe_files):
        order = orders[i]
        ranking = [{"gallery": names[j], "score": float(scores[i, j])} for j in order]
        if stages[i] is not None:  # pruned: which stage scored each entry
            for item, j in zip(ranking, order):
                item["stage"] = STAGE_NAMES[int(stages[i][j])]
        entry = {"probe": path.name, "best": names[order[0]], "ranking": ranking}
        if rankings is not None:
            _match_details(entry, rankings[i], order)
            if entry["not_a_face"]:
                not_faces.append(path.name)
                print(f"{path.name}: overlaps no gallery face: at most {100 * entry['max_overlap']:.0f} % of its "
                      f"points come within {OVERLAP_MM:g} mm of one (under {100 * MIN_FACE_OVERLAP:.0f} %); not a face, "
                      f"or not in the gallery's frame: its ranking means nothing", file=sys.stderr)
        if per_probe[i] is not None:
            entry["seconds"] = per_probe[i]
        results.append(entry)
        print(f"{path.name}: {names[order[0]]} ({scores[i, order[0]]:.4f})")
    report = {
        "method": args.method,
        "p_rate": None if args.method == "pca" else args.p_rate,
        "steer": None if args.method == "pca" else args.steer,
        "prepare": args.prepare,
        "prepared_vertices": args.vertices if args.prepare == "align+crop" else None,
        "workers": args.workers,
        "pruned": bool(args.prune),
        "score": "PCA distance" if args.method == "pca" else "partial-ICP E (RMS mm), lower is better",
        "gallery": names,
        "probes": results,
        "timing_seconds": {"read_and_prepare": t_read, "match": t_match,
                           "per_probe_median": float(np.median(per_probe)) if per_probe[0] is not None else None},
        **({"pca": extra} if extra else {}),
    }
    _cli.write_json(args.json, report)
    if args.csv:
        with open(_cli.with_folder(args.csv), "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["probe"] + names)
            for path, row in zip(probe_files, scores):
                writer.writerow([path.name] + [f"{x:.6g}" for x in row])
    if not_faces:
        raise ValueError(f"{len(not_faces)} of {len(probe_files)} probes overlap no gallery face; {not_faces[0]} first")
    return 0


def _match_details(entry, ranking, order):
    """Each fully matched entry's ICP status, kept share and overlap; the probe's not-a-face flag."""
    for item, j in zip(entry["ranking"], order):
        if ranking.status[j] >= 0:
            item.update(status=ranking.status_name(j), kept_share=float(ranking.kept[j]),
                        overlap=float(ranking.overlap[j]))
    entry["max_overlap"] = float(np.nanmax(ranking.overlap))
    entry["not_a_face"] = ranking.not_a_face


if __name__ == "__main__":
    _cli.run(main)
