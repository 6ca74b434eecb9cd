"""CPD timing and accuracy: ours against pycpd on the same 2,000-point face, the E-step memory at
20,000 points, and EM iteration counts of the multiscale recovery for S = 3, 30, 60, 90 bases
(the paper's Table 1).

    .venv/bin/python benchmarks/cpd.py [--repeats 3] [--points 2000] [--skip-memory] [--skip-table] [--skip-compare]

Both implementations get the same normalised point sets (zero mean, unit RMS radius), so beta,
lambda and w mean the same to both; accuracy is the RMS distance (mm) between the registered
reference and its true position. BLAS runs single-threaded (set before numpy loads) so the ratio
is not distorted by the other jobs on a shared machine. pycpd is optional (requirements-bench.txt).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import sys; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import argparse
import statistics
import time
import tracemalloc

import numpy as np

from facerecon.core.deformation import deformation
from facerecon.core.face import crop, synthetic
from facerecon.core.geometry import mesh, rigid
from facerecon.core.registration import cpd
from facerecon.evaluation import scanner

try:
    import pycpd
except ImportError:  # optional
    pycpd = None

BETA, LAM, W = 1.0, 2.0, 0.1


def face_points(n):
    face = synthetic.synthetic_face(n_vertices=int(n * 1.6))
    c = crop.crop_face(face.vertices, face.faces)
    v = c.vertices
    idx = np.random.default_rng(0).choice(len(v), size=min(n, len(v)), replace=False)
    return v[idx]


def smooth_field(Y):
    def g(c, r):
        return np.exp(-np.sum((Y[:, :2] - np.asarray(c)) ** 2, 1) / (2 * r * r))

    f = np.zeros_like(Y)
    f[:, 2] = 4 * g([35, -15], 15) + 4 * g([-35, -15], 15) - 3 * g([0, -45], 12)
    f[:, 1] = 3 * g([25, -40], 12) + 3 * g([-25, -40], 12)
    return f


def timed(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def rms(a, b):
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def compare(n, repeats):
    """Ours to convergence, then pycpd for the same number of EM iterations (the same model, so
    the same accuracy when the solve is exact), both on the same normalised data."""
    Y = face_points(n)
    rng = np.random.default_rng(1)
    perm = rng.permutation(len(Y))
    R = rigid.euler_xyz(6, -10, 4)
    print(f"\n## {len(Y)} reference points, {len(Y)} scan points (permuted), beta={BETA}, lambda={LAM}, w={W}")
    print(f"{'case':34s} {'median s':>9s} {'iters':>6s} {'RMS mm':>8s} {'time / pycpd':>13s}")
    rows = []
    Yn, cy, ry = cpd.normalise(Y)

    def add(label, seconds, iterations, transformed, truth_n, rx, base):
        rows.append((label, seconds, iterations, rms(transformed, truth_n) * rx,
                     seconds / base if base else float("nan")))

    # nonrigid: X = Y + v
    truth = Y + smooth_field(Y)
    Xn, cx, rx = cpd.normalise(truth[perm])
    truth_n = (truth - cx) / rx
    t_exact, exact = timed(lambda: cpd.nonrigid_cpd(Xn, Yn, beta=BETA, lam=LAM, w=W, rank=0,
                                                    max_iterations=150), repeats)
    t_low, low = timed(lambda: cpd.nonrigid_cpd(Xn, Yn, beta=BETA, lam=LAM, w=W, rank=cpd.AUTO_RANK,
                                                max_iterations=150), repeats)
    base = None
    if pycpd is not None:
        def theirs():
            reg = pycpd.DeformableRegistration(X=Xn, Y=Yn, alpha=LAM, beta=BETA, w=W,
                                               max_iterations=exact.iterations, tolerance=0.0)
            return reg.register()[0], reg.iteration

        base, (ty, it) = timed(theirs, repeats)
        add("nonrigid  pycpd (same iterations)", base, it, ty, truth_n, rx, base)
    add("nonrigid  ours exact", t_exact, exact.iterations, exact.transformed, truth_n, rx, base)
    add(f"nonrigid  ours low-rank {cpd.AUTO_RANK}", t_low, low.iterations, low.transformed, truth_n, rx, base)

    # rigid + scale
    X = rigid.apply(Y, R, np.array([4.0, -2.0, 9.0]), 1.07)
    Xn, cx, rx = cpd.normalise(X[perm])
    truth_n = (X - cx) / rx
    t_rig, rig = timed(lambda: cpd.rigid_cpd(Xn, Yn, w=W, max_iterations=150), repeats)
    base = None
    if pycpd is not None:
        def theirs_rigid():
            reg = pycpd.RigidRegistration(X=Xn, Y=Yn, w=W, scale=True, max_iterations=rig.iterations,
                                          tolerance=0.0)
            return reg.register()[0], reg.iteration

        base, (ty, it) = timed(theirs_rigid, repeats)
        add("rigid+scale  pycpd (same iterations)", base, it, ty, truth_n, rx, base)
    add("rigid+scale  ours", t_rig, rig.iterations, rig.transformed, truth_n, rx, base)
    for label, t, it, err, ratio in rows:
        print(f"{label:34s} {t:9.2f} {it:6d} {err:8.3f} {ratio:13.2f}")
    if pycpd is None:
        print("(pycpd not installed: pip install -r requirements-bench.txt for the comparison)")


def memory(n=20000, iterations=3):
    """Peak traced memory of a few combined-model EM iterations on n points (low-rank kernel)."""
    rng = np.random.default_rng(2)
    Y = rng.normal(size=(n, 3)) * [60, 80, 30]
    X = Y + rng.normal(scale=1.0, size=Y.shape)
    tracemalloc.start()
    t = time.perf_counter()
    res = cpd.similarity_nonrigid_cpd(X, Y, max_iterations=iterations, initial=(1.0, np.eye(3), np.zeros(3)))
    seconds = time.perf_counter() - t
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    print(f"\n## memory: {n} x {n} points, combined model, rank {cpd.AUTO_RANK}, {res.iterations} EM iterations")
    print(f"peak traced numpy memory {peak / 1e6:.0f} MB (a dense P would be {8 * n * n / 1e9:.1f} GB, "
          f"an M x N x D difference {24 * n * n / 1e9:.1f} GB); {seconds:.0f} s")


def iteration_table():
    """EM iterations of the multiscale recovery against the number of bases S (paper's Table 1)."""
    ref = synthetic.synthetic_face(n_vertices=6000)
    smile = synthetic.synthetic_face(expression=synthetic.FaceExpression(smile=0.8), n_vertices=6000)
    Vr, Fr = scanner.range_scan(ref.vertices, ref.faces, spacing=3.0)
    Vr, Fr = (lambda c: (c.vertices, c.faces))(crop.crop_face(Vr, Fr))
    Vs, Fs = scanner.range_scan(smile.vertices, smile.faces, spacing=3.0, offset=(1.2, 1.8))
    Vs, Fs = (lambda c: (c.vertices, c.faces))(crop.crop_face(Vs, Fs))
    print(f"\n## EM iterations against S (reference {len(Vr)}, scan {len(Vs)} points, smile 0.8)")
    print(f"{'S':>4s} {'iterations':>10s} {'seconds':>8s}   paper: 18, 31, 35, 59")
    for S in (3, 30, 60, 90):
        t = time.perf_counter()
        res = deformation.recover_deformation(Vr, Fr, Vs, Fs, method="cpd-mm", bases=S)
        print(f"{S:4d} {res.iterations:10d} {time.perf_counter() - t:8.1f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--points", type=int, default=2000)
    ap.add_argument("--skip-memory", action="store_true")
    ap.add_argument("--skip-table", action="store_true")
    ap.add_argument("--skip-compare", action="store_true", help="no timing against pycpd")
    args = ap.parse_args()
    if not args.skip_compare:
        compare(args.points, args.repeats)
    if not args.skip_table:
        iteration_table()
    if not args.skip_memory:
        memory()


if __name__ == "__main__":
    main()
