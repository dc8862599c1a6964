# %% [markdown]
# # Pictures of the paper's two plates for the README
#
# Runs the coarse version of the scene (``run_demo.coarse_scene``: 4 x 2 elements, 6 modes,
# 20 s) with the ``kg`` model and ``--fields``, then renders the deformed plates in the
# inertial frame (``flexdyn render``) and copies plate 2's monitor plot, into ``docs/``:
#
# * ``docs/paper_two_plates.png`` - both plates at the time of plate 2's peak deflection;
# * ``docs/paper_two_plates_monitor.png`` - plate 2's centre-point history (Figs. 4-5).
#
# Run: ``python demos/paper_two_plates/make_pictures.py`` (about a minute).

# %%
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
sys.path.insert(0, str(HERE))

from run_demo import coarse_scene  # noqa: E402

MAX_BYTES = 200_000
T_PICTURE = 10.0


def flexdyn(*args, ok=(0,)) -> None:
    """Run ``flexdyn ARGS`` (a fresh process: DOLFINx and VTK never share one)."""
    status = subprocess.run([sys.executable, "-m", "flexdyn.cli", *map(str, args)],
                            cwd=ROOT).returncode
    if status not in ok:
        raise SystemExit(f"flexdyn {' '.join(map(str, args))}: exit status {status}")


# %% [markdown]
# On the coarse mesh plate 2's effective stiffness loses definiteness at about 12 s (the 2 mm
# plate is loaded past buckling, see ``run_demo.py``) and the run stops there with exit
# status 3, keeping its fields. The picture is taken at ``T_PICTURE`` = 10 s, before that,
# with the default scale (the run's peak drawn as 10 % of a plate's length).

# %%
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="README pictures of the paper's two plates")
    parser.add_argument("--docs", type=Path, default=ROOT / "docs")
    parser.add_argument("--size", default="800x600")
    args = parser.parse_args(argv)
    args.docs.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        # the scene file is kept in tmp for the render step (summary.json names it)
        scene = coarse_scene(tmp)
        run = tmp / "kg"
        flexdyn("--quiet", "run", scene, "--model", "kg", "--t-end", 20, "--fields",
                "--out", run, ok=(0, 3))
        t_reached = json.loads((run / "summary.json").read_text())["t_reached"]
        picture = args.docs / "paper_two_plates.png"
        flexdyn("--quiet", "render", run, "--time", min(T_PICTURE, t_reached),
                "--size", args.size, "--out", picture)
        monitor = args.docs / "paper_two_plates_monitor.png"
        shutil.copyfile(run / "plots" / "plate2.png", monitor)
    for path in (picture, monitor):
        size = path.stat().st_size
        print(f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}: "
              f"{size / 1000:.0f} kB")
        if size > MAX_BYTES:
            print(f"warning: {path.name} is larger than {MAX_BYTES // 1000} kB", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
