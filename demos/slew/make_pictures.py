# %% [markdown]
# # Pictures of the slewing spacecraft from a finished run
#
# From the output of ``run_demo.py`` (``--from DIR``, default ``results/slew``), per scene
# (``bangbang``, ``pd``) one figure, ``fig_SCENE.png`` in ``--out`` (default: DIR): the hub's
# angle and rate, theta - theta_rigid and wing 1's tip deflection u3, every model and the
# rigid answer overlaid (``run_demo.figure``; the numbers are read back from the run
# directories, ``run_demo.scene_rows``, nothing is run again).
#
# Run: ``python demos/slew/make_pictures.py --from results/slew --out demos/slew/expected``.

# %%
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from run_demo import AFTER, SCENES, TITLES, figure, load_scene, scene_rows  # noqa: E402

MAX_BYTES = 200_000


def pictures(demo: Path, out: Path) -> list[Path]:
    """One figure per scene that ``demo`` has a full run of (its scene file named there)."""
    written = []
    for name in SCENES:
        full = demo / name / "full" / "summary.json"
        if not full.exists():
            continue
        scene = load_scene(json.loads(full.read_text())["scene_path"])
        rows = scene_rows(name, scene, demo / name)
        written.append(figure(TITLES[name], rows, AFTER[name], out / f"fig_{name}.png"))
    return written


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="pictures of the slewing spacecraft")
    parser.add_argument("--from", dest="demo", type=Path, default=Path("results") / "slew",
                        help="run_demo.py's output directory")
    parser.add_argument("--out", type=Path, default=None, help="default: --from")
    args = parser.parse_args(argv)
    written = pictures(args.demo, args.out or args.demo)
    if not written:
        print(f"error: no run of {', '.join(SCENES)} under {args.demo}", file=sys.stderr)
        return 2
    for path in written:
        size = path.stat().st_size
        print(f"{path}: {size / 1000:.0f} kB")
        if size > MAX_BYTES:
            print(f"warning: {path.name} is larger than {MAX_BYTES // 1000} kB", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
