"""Write a simulated FRGC-like set of face scans from a face model (``evaluation.frgc_like``).

    python scripts/frgc_like_set.py --model ICT_OR_SURREY.npz --scans N --out DIR
        [--vertices 2000] [--seed 0] [--prepare truth|align] [--workers N]

Subjects of 2 neutral, 1 smile and 1 surprise scan, each a virtual range scan of its own (pose,
pixel grid, noise, expression strength), prepared in the canonical frame (``truth``: the model's
landmarks with a 1 deg / 1 mm error; ``align``: the automatic alignment) and cropped, about
``--vertices`` vertices each. Files ``DIR/sSS_EXPRESSION_TAKE.ply`` and ``DIR/labels.csv`` (file,
subject, expression): the input of ``scripts/all_vs_all.py --prepare none``.
"""

import sys, os; sys.path.insert(0, os.path.dirname(os.path.abspath(__file__))); import _bootstrap  # noqa

import _cli


def parse_args(argv):
    p = _cli.ArgumentParser(description="Write a simulated FRGC-like set of prepared face scans.")
    p.add_argument("--model", required=True, help="ICT or Surrey face model (.npz or its folder)")
    p.add_argument("--scans", type=int, required=True, help="number of scans (4 per subject)")
    p.add_argument("--out", required=True, help="folder to write the PLY files and labels.csv into")
    p.add_argument("--vertices", type=int, default=2000, help="about this many vertices per face (default 2000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--prepare", choices=("truth", "align"), default="truth")
    p.add_argument("--workers", type=int, default=1)
    args = p.parse_args(argv)
    if args.scans < 8:
        p.error(f"--scans must be >= 8 (two subjects), got {args.scans}")
    if args.vertices < 100:
        p.error(f"--vertices must be >= 100, got {args.vertices}")
    if args.workers < 1:
        p.error(f"--workers must be >= 1, got {args.workers}")
    return args


def main(argv):
    args = parse_args(argv)
    _cli.check_output_folder(args.out, "--out")
    from facerecon.evaluation.face_model import load_face_model
    from facerecon.evaluation.frgc_like import frgc_like_set, write_set
    from facerecon.facerecon_addon.mesh_io import save_mesh

    scans = frgc_like_set(load_face_model(args.model), args.scans, seed=args.seed, vertices=args.vertices,
                          prepare=args.prepare, workers=args.workers)
    labels = write_set(args.out, scans, save_mesh)
    print(f"{len(scans)} scans of {len({s.subject for s in scans})} subjects in {args.out} (labels {labels})")
    return 0


if __name__ == "__main__":
    _cli.run(main)
