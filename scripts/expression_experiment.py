"""The partial-ICP paper's expression experiment: rank-1 rate per probe set for every p-rate, and PCA.

    python scripts/expression_experiment.py --data DIR_or_MODEL --json OUT.json --plot OUT.png
        [--model MODEL] [--subjects 40] [--seed 0] [--identity-scale 1.0]
        [--prepare align|truth|none|align+crop] [--p-rates 0.05,0.1,...] [--cold-start]
        [--tolerance 1e-4] [--max-iterations 50] [--workers N] [--npz SCORES.npz] [--save-scans DIR]

Data, either
- a face model (``--model PATH`` or ``--data PATH`` with an ICT/Surrey ``.npz`` or its folder): the
  script generates the paper's database, ``--subjects`` x 9 scans (3 neutral, 2 smile, 2 surprise,
  2 sad), see ``evaluation.expression_set``; ``--prepare align`` (default) aligns and crops every scan
  automatically, ``truth`` places it by the model's true landmarks with a 1 deg / 1 mm error;
- or a folder of mesh files named ``SUBJECT_EXPRESSION_TAKE.ply|obj|stl`` (e.g. ``s07_smile_2.ply``;
  expressions neutral / smile / surprise / sad, others become extra probe sets); ``--prepare none``
  (default: the files are aligned and cropped), ``align`` or ``align+crop``.

Protocol: gallery = each subject's lowest-numbered neutral scan; probe sets smile, surprise, sad,
neutral and whole (all probes). Scores: partial-ICP E for the paper's 12 p-rates and the single best
pair after ICP on all pairs (``core.recognition.recognition.paper_sweep``); p-rates run warm-started from the
next larger one unless ``--cold-start`` (the paper's independent runs). PCA: 40 components of the
depth images of all scans. Prints the tables of the paper's Fig. 4 and Fig. 5, writes them as JSON,
and draws both figures into one PNG (OpenCV, ``scripts/_plot.py``).
"""

import sys, os; sys.path.insert(0, os.path.dirname(os.path.abspath(__file__))); import _bootstrap  # noqa

import time
from pathlib import Path

import numpy as np

import _cli

from facerecon.core.recognition.recognition import PAPER_P_RATES, SINGLE_PAIR, Scoring
from facerecon.core.registration.trim import check_p_rate

PAPER = {  # the paper's reported figures (sec. 4.2, 4.3)
    "whole_best_p_rate": 0.9688, "whole_p1": 0.8969, "pca_non_neutral": 0.7541, "pca_neutral": 0.925,
}


def _is_model(path: Path) -> bool:
    if path.is_file():
        return path.suffix == ".npz"
    return path.is_dir() and any(path.glob("*.npz"))


def parse_args(argv):
    p = _cli.ArgumentParser(description="Rank-1 rates of partial ICP per p-rate and of PCA under expressions.")
    p.add_argument("--data", help="folder of SUBJECT_EXPRESSION_TAKE mesh files, or a face model (.npz or folder)")
    p.add_argument("--model", help="face model to generate the database from (same as --data MODEL)")
    p.add_argument("--subjects", type=int, default=40, help="generated subjects (default 40)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--identity-scale", type=_cli.finite_float, default=1.0,
                   help="factor on the generated identity coefficients (< 1: look-alike subjects)")
    p.add_argument("--prepare", choices=("align", "truth", "none", "align+crop"),
                   help="generated scans: align (default) | truth; mesh folders: none (default) | align | align+crop")
    p.add_argument("--p-rates", default=",".join(f"{x:g}" for x in PAPER_P_RATES),
                   help="comma-separated p-rates (default: the paper's twelve)")
    p.add_argument("--no-single-pair", action="store_true", help="skip the single-best-pair score")
    p.add_argument("--cold-start", action="store_true", help="start every p-rate from the canonical alignment")
    p.add_argument("--tolerance", type=_cli.finite_float, default=1e-4, help="ICP stop: relative change of E (default 1e-4)")
    p.add_argument("--max-iterations", type=int, default=50)
    p.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    p.add_argument("--json", required=True, help="write the tables here")
    p.add_argument("--plot", help="draw Fig. 4 and Fig. 5 into this PNG")
    p.add_argument("--npz", help="also save the score tensors and labels here")
    p.add_argument("--save-scans", help="write the generated scans as PLY files into this folder")
    args = p.parse_args(argv)
    if (args.data is None) == (args.model is None):
        p.error("give exactly one of --data and --model")
    source = Path(args.model or args.data)
    args.generate = args.model is not None or _is_model(source)
    args.source = source
    allowed = ("align", "truth") if args.generate else ("none", "align", "align+crop")
    args.prepare = args.prepare or allowed[0]
    if args.prepare not in allowed:
        p.error(f"--prepare {args.prepare} is not for {'a face model' if args.generate else 'a mesh folder'}: use {allowed}")
    try:
        args.p_rates = [check_p_rate(x.strip(), "--p-rates") for x in args.p_rates.split(",") if x.strip()]
    except ValueError as exc:
        p.error(str(exc))
    if not args.p_rates:
        p.error("--p-rates is empty")
    for name in ("subjects", "workers", "max_iterations"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    if not args.identity_scale > 0:
        p.error("--identity-scale must be > 0")
    return args


class _Progress:
    """One line on stderr every ``step`` of the work, with the time left estimated."""

    def __init__(self, what, step=0.05):
        self.what, self.step, self.next, self.t0 = what, step, step, time.perf_counter()

    def __call__(self, done, total):
        f = done / total
        if f + 1e-12 >= self.next or done == total:
            spent = time.perf_counter() - self.t0
            left = spent * (1 - f) / max(f, 1e-9)
            print(f"  {self.what}: {100 * f:5.1f} %  {spent:7.0f} s spent, ~{left:.0f} s left", file=sys.stderr, flush=True)
            self.next = f + self.step


def _generated(args):
    from facerecon.evaluation.expression_set import ScanSettings, generate_expression_set
    from facerecon.evaluation.face_model import load_face_model

    model = load_face_model(args.source)
    scans = generate_expression_set(model, args.subjects, seed=args.seed, prepare=args.prepare,
                                    settings=ScanSettings(identity_scale=args.identity_scale),
                                    workers=args.workers, progress=_Progress("scans"))
    failed = [s.name for s in scans if s.prepared_by not in ("align", "truth")]
    info = {"source": f"generated from {model.name} model {args.source}", "subjects": args.subjects,
            "seed": args.seed, "identity_scale": args.identity_scale, "prepare": args.prepare,
            "alignment_failures": failed}
    return ([(s.vertices, s.faces) for s in scans], [s.subject for s in scans],
            [s.expression for s in scans], [s.take for s in scans], [s.name for s in scans], info)


def _from_folder(args):
    import _meshdir

    from facerecon.core.recognition.recognition import prepare_face
    from facerecon.evaluation.expression_set import parse_scan_name

    files = _meshdir.mesh_files(args.source, "data")
    _meshdir.distinct_stems(files, "scans")  # one scan per SUBJECT_EXPRESSION_TAKE (and --save-scans name)
    labels = []
    for f in files:
        try:
            labels.append(parse_scan_name(f.stem))
        except ValueError as exc:
            raise ValueError(f"{f.name}: {exc}") from None
    meshes = []
    for f, (v, faces) in zip(files, _meshdir.read_meshes(files)):
        try:
            meshes.append(prepare_face(v, faces, args.prepare))
        except ValueError as exc:
            raise ValueError(f"{f.name}: {exc}") from None
    subjects, expressions, takes = zip(*labels)
    info = {"source": f"mesh folder {args.source}", "prepare": args.prepare, "files": len(files)}
    return meshes, list(subjects), list(expressions), list(takes), [f.stem for f in files], info


def _save_scans(folder, meshes, names):
    from facerecon.facerecon_addon.mesh_io import save_mesh

    Path(folder).mkdir(parents=True, exist_ok=True)
    for (v, f), name in zip(meshes, names):
        save_mesh(Path(folder) / f"{name}.ply", v, f)


def _table(result) -> str:
    sets = result.set_names
    lines = ["rank-1 (%)      " + "".join(f"{s:>10}" for s in sets) + "   (probes: "
             + ", ".join(f"{s} {n}" for s, n in zip(sets, result.set_sizes)) + ")"]
    for label, row in zip(result.labels, result.rank1):
        lines.append(f"{label:<16}" + "".join(f"{100 * v:10.2f}" for v in row))
    lines.append(f"{'PCA':<16}" + "".join(f"{100 * v:10.2f}" for v in result.pca_rank1))
    return "\n".join(lines)


def _fig5(result) -> str:
    sets = result.set_names
    best = result.best("whole")
    p1 = result.labels.index("p=1") if "p=1" in result.labels else None
    lines = ["Fig. 5 (%)      " + "".join(f"{s:>10}" for s in sets)]
    lines.append(f"{'PCA':<16}" + "".join(f"{100 * v:10.2f}" for v in result.pca_rank1))
    if p1 is not None:
        lines.append(f"{'ICP (p=1)':<16}" + "".join(f"{100 * v:10.2f}" for v in result.rank1[p1]))
    lines.append(f"{'best ' + result.labels[best]:<16}" + "".join(f"{100 * v:10.2f}" for v in result.rank1[best]))
    return "\n".join(lines)


def _summary(result):
    sets = list(result.set_names)
    expressive = [sets.index(s) for s in ("smile", "surprise", "sad") if s in sets]
    sizes = result.set_sizes[expressive]

    def non_neutral(row):
        return float(np.dot(row[expressive], sizes) / sizes.sum()) if expressive else None

    whole = sets.index("whole")
    best = result.best("whole")
    out = {"best_scoring": result.labels[best], "whole_best": float(result.rank1[best, whole]),
           "non_neutral_best": non_neutral(result.rank1[best]),
           "pca_whole": float(result.pca_rank1[whole]), "pca_non_neutral": non_neutral(result.pca_rank1)}
    if "p=1" in result.labels:
        p1 = result.labels.index("p=1")
        out.update(whole_p1=float(result.rank1[p1, whole]), non_neutral_p1=non_neutral(result.rank1[p1]))
    if "neutral" in sets:
        out["pca_neutral"] = float(result.pca_rank1[sets.index("neutral")])
    return out


def _whole_set_metrics(result, subjects):
    """CMC (ranks 1-5), EER and verification rate at FAR 0.1 % / 1 % on the whole probe set, for the
    best scoring, p = 1 and PCA (``core.recognition.metrics``)."""
    from facerecon.core.recognition.metrics import cmc, equal_error_rate, roc, same_identity_mask, verification_rate_at_far

    subjects = np.asarray(subjects)
    probe_labels, gallery_labels = subjects[result.probe_index], subjects[result.gallery_index]
    genuine = same_identity_mask(probe_labels, gallery_labels)
    rows = {result.labels[result.best("whole")]: result.scores[result.best("whole")], "PCA": result.pca_scores}
    if "p=1" in result.labels:
        rows["p=1"] = result.scores[result.labels.index("p=1")]
    out = {}
    for name, scores in rows.items():
        curve = roc(scores, genuine)
        out[name] = {"cmc_1_to_5": cmc(scores, probe_labels, gallery_labels, max_rank=5).tolist(),
                     "eer": equal_error_rate(curve),
                     "vr_at_far_0.1%": verification_rate_at_far(curve, 0.001),
                     "vr_at_far_1%": verification_rate_at_far(curve, 0.01)}
    return out


def _plot(path, result):
    import _plot

    sets = result.set_names
    rates = [(k, float(label[2:])) for k, label in enumerate(result.labels)
             if label.startswith("p=") and "," not in label and label != "p=auto"]
    single = result.labels.index("single pair") if "single pair" in result.labels else None
    xs = [x for _, x in rates]

    def series(with_single):
        out = []
        for s, name in enumerate(sets):
            pts = [(x, 100 * result.rank1[k, s]) for k, x in rates]
            if with_single and single is not None:
                pts = [(0.0, 100 * result.rank1[single, s])] + pts
            out.append((name, [p[0] for p in pts], [p[1] for p in pts]))
        return out

    def limits(values):
        lo = max(0.0, np.floor((min(values) - 2) / 5) * 5)
        return lo, 100.0 + (100 - lo) * 0.03

    ticks = [0, 0.2, 0.4, 0.6, 0.8, 1.0]
    tick_labels = ["1 pair" if single is not None else "0"] + [f"{t:g}" for t in ticks[1:]]
    full = series(True)
    lo, hi = limits([y for _, _, ys in full for y in ys])
    a = _plot.line_chart(full, title="Fig. 4(a) rank-1 vs p-rate", xlabel="p-rate (x = 0: single best pair)",
                         ylabel="rank-1 (%)", x_range=(-0.03, 1.03), y_range=(lo, hi), x_ticks=ticks,
                         x_tick_labels=tick_labels, y_ticks=np.arange(lo, 100.1, 10 if 100 - lo > 30 else 5),
                         detached_first=single is not None)
    zoom = series(False)
    lo, hi = limits([y for _, _, ys in zoom for y in ys])
    step = 1 if 100 - lo <= 10 else (2 if 100 - lo <= 20 else 5)
    b = _plot.line_chart(zoom, title="Fig. 4(b) zoom, p-rates only", xlabel="p-rate", ylabel="rank-1 (%)",
                         x_range=(min(xs) - 0.03, 1.03), y_range=(lo, hi), x_ticks=ticks[1:],
                         y_ticks=np.arange(lo, 100.1, step))
    best = result.best("whole")
    bars = [("PCA", 100 * result.pca_rank1)]
    if "p=1" in result.labels:
        bars.append(("ICP p=1", 100 * result.rank1[result.labels.index("p=1")]))
    bars.append((f"partial ICP {result.labels[best]}", 100 * result.rank1[best]))
    c = _plot.bar_chart(sets, bars, title="Fig. 5 rank-1: PCA vs partial ICP", ylabel="rank-1 (%)",
                        y_range=(0, 140), y_ticks=range(0, 101, 20))
    _plot.save_side_by_side(path, [a, b, c])


def check_outputs(args) -> None:
    """Every output path, before hours of work: writable, and the extensions numpy and OpenCV keep
    (``np.savez_compressed`` would append .npz to any other name)."""
    _cli.check_output(args.json, "--json")
    _cli.check_output(args.plot, "--plot", image=True)
    _cli.check_output(args.npz, "--npz", (".npz",))
    if args.save_scans:
        _cli.check_output_folder(args.save_scans, "--save-scans")


def main(argv):
    args = parse_args(argv)
    check_outputs(args)
    from facerecon.evaluation.expression_experiment import run_experiment

    t0 = time.perf_counter()
    meshes, subjects, expressions, takes, names, info = (_generated if args.generate else _from_folder)(args)
    t_data = time.perf_counter() - t0
    print(f"{len(meshes)} scans ({info['source']}, prepare={args.prepare}) in {t_data:.0f} s; "
          f"median {int(np.median([len(m[0]) for m in meshes]))} vertices", file=sys.stderr)
    if info.get("alignment_failures"):
        print(f"  automatic alignment failed on {len(info['alignment_failures'])} scans (placed by the true frame)",
              file=sys.stderr)
    if args.save_scans:
        _save_scans(args.save_scans, meshes, names)

    scorings = [Scoring(p) for p in args.p_rates]
    if not args.no_single_pair:
        scorings.append(Scoring(1.0, SINGLE_PAIR))
    result = run_experiment(meshes, subjects, expressions, takes, scorings, workers=args.workers,
                            icp_options={"tolerance": args.tolerance, "max_iterations": args.max_iterations},
                            warm_start=not args.cold_start, progress=_Progress("matching"))
    print(_table(result))
    print()
    print(_fig5(result))
    summary = _summary(result)
    verification = _whole_set_metrics(result, subjects)
    print("\nwhole set      CMC rank 1..5 (%)                     EER (%)  VR@FAR 0.1 % / 1 % (%)")
    for name, m in verification.items():
        print(f"{name:<14} " + " ".join(f"{100 * c:6.2f}" for c in m["cmc_1_to_5"])
              + f"   {100 * m['eer']:6.2f}   {100 * m['vr_at_far_0.1%']:6.2f} / {100 * m['vr_at_far_1%']:6.2f}")
    print(f"\nbest: {summary['best_scoring']} whole {100 * summary['whole_best']:.2f} % "
          f"(paper 96.88 %); p=1 whole {100 * summary.get('whole_p1', float('nan')):.2f} % (paper 89.69 %); "
          f"PCA non-neutral {100 * summary['pca_non_neutral']:.2f} % (paper 75.41 %)")
    print(f"time: data {t_data:.0f} s, partial ICP {result.icp_seconds:.0f} s, PCA {result.pca_seconds:.1f} s, "
          f"{args.workers} worker(s)")
    report = {
        "data": info,
        "protocol": {"gallery": [names[i] for i in result.gallery_index], "probe_sets": dict(zip(result.set_names, result.set_sizes.tolist()))},
        "settings": {"p_rates": args.p_rates, "single_pair": not args.no_single_pair, "warm_start": not args.cold_start,
                     "tolerance": args.tolerance, "max_iterations": args.max_iterations, "workers": args.workers},
        "rank1": {label: dict(zip(result.set_names, row.tolist())) for label, row in zip(result.labels, result.rank1)},
        "pca": {"rank1": dict(zip(result.set_names, result.pca_rank1.tolist())),
                "components": result.pca_components, "energy": result.pca_energy},
        "summary": summary,
        "whole_set_metrics": verification,
        "paper": PAPER,
        "timing_seconds": {"data": t_data, "partial_icp": result.icp_seconds, "pca": result.pca_seconds,
                           "total": time.perf_counter() - t0},
    }
    _cli.write_json(args.json, report)
    if args.plot:
        _plot(_cli.with_folder(args.plot), result)
    if args.npz:
        np.savez_compressed(_cli.with_folder(args.npz), scores=result.scores, pca_scores=result.pca_scores, labels=np.array(result.labels),
                            probes=np.array([names[i] for i in result.probe_index]),
                            gallery=np.array([names[i] for i in result.gallery_index]))
    return 0


if __name__ == "__main__":
    _cli.run(main)
