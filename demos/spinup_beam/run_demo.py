# %% [markdown]
# # The spin-up beam (Kane, Ryan & Banerjee 1987)
#
# A 10 m aluminium beam clamped on the axis of a hub spun up from rest to Omega = 4 rad/s
# in T = 15 s, theta_dot = (Omega/T)(t - (T/2 pi) sin(2 pi t/T)). The hub turns about the
# beam's x3 axis, so the beam bends in the plane of rotation along x2, with
# EI = 14000 N m^2 and lowest in-plane frequency 3.798 rad/s, below the final spin.
#
# * ``linear``, the conventional modal model: spin softening -Omega^2 without the
#   centrifugal tension's geometric stiffness. Its stiffness loses definiteness once the
#   spin passes 3.8 rad/s, the tip diverges, and the run is reported unstable (exit 3).
# * ``kg``, the paper's model: K_G from the static centrifugal solution keeps it bounded.
#   The tip lags by tenths of a metre during the spin-up and oscillates by millimetres
#   afterwards.
#
# Run: ``python demos/spinup_beam/run_demo.py [--coarse]``. The full-order comparison is
# in ``expected/`` (``flexdyn compare``).

# %%
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from flexdyn.errors import FlexdynError  # noqa: E402
from flexdyn.run import RunOptions, run_reduced  # noqa: E402
from flexdyn.scene import load_scene  # noqa: E402


# %%
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="the spin-up beam, linear and kg models")
    parser.add_argument("--coarse", action="store_true", help="10 elements, 6 modes")
    parser.add_argument("--out", type=Path, default=Path("results") / "spinup_beam")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = HERE / "scene.toml"
        if args.coarse:
            text = path.read_text().replace("nx = 20", "nx = 10").replace("n_modes = 8", "n_modes = 6")
            path = Path(tmp) / "scene.toml"
            path.write_text(text)
        try:
            scene = load_scene(path)
            for model in ("linear", "kg"):
                s = run_reduced(scene, RunOptions(model=model, out=args.out / model)).summary
                t, u2 = s["t_reached"], s["peaks"]["beam.tip.u2"]
                print(f"{model:>6}: t = 0..{t:.3g} s, peak |tip u2| = {u2['value']:.3g} m "
                      f"at t = {u2['time']:.3g} s, online {s['wall_time_s']['online']:.3f} s")
                print(f"        {'stable' if s['stable'] else 'unstable: ' + s['reason']}")
                print(f"        plots in {args.out / model / 'plots'}/")
        except FlexdynError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return exc.exit_status
    return 0


if __name__ == "__main__":
    sys.exit(main())
