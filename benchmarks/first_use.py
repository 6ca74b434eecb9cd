"""The first operators after an install, without and with the kernels' warm-up (seconds).

    python benchmarks/first_use.py [--runs 1]

Builds this Blender line's zip for this machine, then per run two fresh bpy processes
(``tests/blender/first_use.py``: a new Blender user folder, an empty ``NUMBA_CACHE_DIR``): one with
the warm-up off, whose first Match Faces compiles the kernels, and one where enabling the add-on
starts the warm-up child and the operators run after it finished. Prints the first Match /
Identify / Align / Deformation times, the warm-up's wall time (from the end of the install) and its
CPU time (the child's), the same for a second child on the filled cache (what each later Blender
start costs: "rewarm"), and how many kernels each process compiled. Medians over ``--runs``.
"""

import sys, os; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import argparse
import json
import statistics
import subprocess
import tempfile
from pathlib import Path

import build_extension

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "tests" / "blender" / "first_use.py"
COLUMNS = ("match_s", "identify_s", "align_s", "deformation_s", "warm_up_wall_s", "warm_up_cpu_s",
           "rewarm_wall_s", "rewarm_cpu_s")


def first_use(zip_path, warm_up: bool) -> dict:
    with tempfile.TemporaryDirectory(prefix="facerecon-first-use-") as work:
        cmd = [sys.executable, str(SCRIPT), str(zip_path), work] + (["--warm-up"] if warm_up else [])
        run = subprocess.run(cmd, capture_output=True, text=True)
        if run.returncode != 0:
            sys.exit(f"first_use.py failed:\n{run.stderr[-3000:]}")
        return json.loads(run.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=1)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="facerecon-dist-") as dist:
        zip_path = build_extension.build_single_platform(build_extension.host_platform(), Path(dist))
        rows = {"warm-up off": [], "warm-up on": []}
        for _ in range(args.runs):
            rows["warm-up off"].append(first_use(zip_path, False))
            rows["warm-up on"].append(first_use(zip_path, True))
    print(f"Python {sys.version_info[0]}.{sys.version_info[1]}, {args.runs} run(s), seconds (median)")
    print(f"| {'':12} | " + " | ".join(c[:-2].replace('_', ' ') for c in COLUMNS) + " | kernels compiled by the operators |")
    print("|---" * (len(COLUMNS) + 2) + "|")
    for name, runs in rows.items():
        cells = [f"{statistics.median(r[c] for r in runs):.2f}" if c in runs[0] else "-" for c in COLUMNS]
        compiled = statistics.median(len(r["compiled"]) for r in runs)
        print(f"| {name:12} | " + " | ".join(cells) + f" | {compiled:g} of {runs[0]['kernels']} |")


if __name__ == "__main__":
    main()
