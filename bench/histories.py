"""Fixed-step histories of every model, this tree against another one: the refactoring
check of the time-stepping core (a change of structure must leave each fixed-step history
equal to rounding, 1e-12 relative to the history's peak).

Each case runs ``flexdyn run`` at a fixed ``--dt`` in its own process, once with this
tree's flexdyn and once with the other tree's (a ``git worktree`` of the earlier commit),
and the largest difference of every history column, relative to that column's peak, is
printed with the worst case.

Run: ``python3 bench/histories.py --other /tmp/start [--only kg,nl]``; ``--keep DIR``
keeps the runs.
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
BEAM = "demos/spinup_beam/omega6.toml"
PLATE = "demos/paper_two_plates/plate2.toml"
EXTREME = "demos/extreme/violent_spinup.toml"
# (name, scene, model, extra arguments)
CASES = [
    ("beam-linear", BEAM, "linear", ["--dt", "0.01", "--t-end", "8"]),
    ("beam-kg", BEAM, "kg", ["--dt", "0.01", "--t-end", "8"]),
    ("beam-nl", BEAM, "nl", ["--dt", "0.01", "--t-end", "8"]),
    ("beam-full", BEAM, "full", ["--dt", "0.02", "--t-end", "2"]),
    ("plate-kg", PLATE, "kg", ["--dt", "0.02", "--t-end", "10"]),
    ("plate-nl", PLATE, "nl", ["--dt", "0.02", "--t-end", "10"]),
    ("plate-full", PLATE, "full", ["--dt", "0.02", "--t-end", "0.6"]),
    ("violent-kg", EXTREME, "kg", ["--dt", "0.005", "--t-end", "3"]),
    ("violent-nl", EXTREME, "nl", ["--dt", "0.005", "--t-end", "3"]),
]

LAUNCH = """
import sys
sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in type(f).__name__.lower()]
sys.path.insert(0, {tree!r})
import flexdyn
from pathlib import Path
assert Path(flexdyn.__file__).resolve().is_relative_to(Path({tree!r}).resolve())
from flexdyn.cli import main
sys.exit(main(sys.argv[1:]))
"""


def run_case(tree: Path, case: tuple, out: Path) -> Path:
    """One fixed-step run of ``case`` by the flexdyn in ``tree``; its history file."""
    _, scene, model, extra = case
    cmd = [sys.executable, "-c", LAUNCH.format(tree=str(tree)), "run", str(tree / scene),
           "--model", model, "--out", str(out), "--no-plots", *extra]
    subprocess.run(cmd, check=True, capture_output=True, text=True,
                   env={**os.environ, "OMP_NUM_THREADS": "1"})
    return out / "history.csv"


def read_history(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path) as f:
        columns = next(csv.reader(f))
    return columns, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def difference(a: Path, b: Path) -> tuple[float, str]:
    """The largest difference of a column between the two histories, relative to the
    column's peak, and the column."""
    ca, da = read_history(a)
    cb, db = read_history(b)
    if ca != cb or da.shape != db.shape:
        return float("inf"), f"columns/shape differ: {da.shape} vs {db.shape}"
    peak = np.maximum(np.abs(da).max(axis=0), 1e-300)
    rel = np.abs(da - db).max(axis=0) / peak
    j = int(np.argmax(rel))
    return float(rel[j]), ca[j]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--other", required=True, type=Path, help="the other tree (a worktree)")
    ap.add_argument("--only", default="", help="comma-separated case-name substrings")
    ap.add_argument("--keep", type=Path, default=None)
    args = ap.parse_args()
    keys = [k for k in args.only.split(",") if k]
    cases = [c for c in CASES if not keys or any(k in c[0] for k in keys)]
    work = args.keep or Path(tempfile.mkdtemp(prefix="histories-"))
    print(f"{'case':14s} {'max rel diff':>13s}  column")
    worst = 0.0
    for case in cases:
        mine = run_case(ROOT, case, work / f"{case[0]}-this")
        other = run_case(args.other.resolve(), case, work / f"{case[0]}-other")
        rel, column = difference(mine, other)
        worst = max(worst, rel)
        print(f"{case[0]:14s} {rel:13.3e}  {column}", flush=True)
    print(f"worst {worst:.3e} (1e-12 is the refactoring bound)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
