# %% [markdown]
# # The paper's two plates (Yang, Zhang, Song & Chen 2006)
#
# Two aluminium plates, 2.0 m x 1.2 m x 2 mm (E = 70 GPa, rho = 2766 kg/m^3, nu = 0.3, our
# choice), on a body whose motion is prescribed for 80 s (``scene.toml`` beside this file
# states our reading of the paper in full):
#
# * plate 1 is clamped along its short edge to a hub that turns about that edge's line
#   (the panel's x2 axis) at a constant 4 rad/s;
# * plate 2 is clamped to an arm hinged at plate 1's free edge, turning about a parallel
#   axis at theta_dot = 0.1 (t - (20/pi) sin(pi t / 20)) rad/s relative to plate 1, i.e. the
#   spin-up profile with Omega/T = 0.1 and T = 40 s (``spinup(4, 40)``).
#
# The reduced equations (FORMULATION.md section 4) are
#
#     q'' + G(t) q' + [K_r + K_alpha(t) + K_omega(t) + K_G(t)] q = Q(t).
#
# Plate 1 spins about an axis in its own plane at 4 rad/s, above its first bending
# frequency (about 2.65 rad/s). Its deflection lies in the plane of rotation, so spin
# softening -Omega^2 acts on it: the conventional model (``linear``, without K_G) loses
# definiteness at once and diverges. The centrifugal tension's geometric stiffness K_G keeps
# plate 1 stable. Plate 2 is driven by its hinge's tangential acceleration and by the hub's
# centripetal acceleration (32 m/s^2 at the hinge), which turns across plate 2 as its hinge
# angle grows. Once that acceleration turns into compression along the plate, the
# linearized model with K_G also loses definiteness: the 2 mm plate is loaded past its
# buckling load. The demo reports this rather than print numbers.
#
# Run: ``python demos/paper_two_plates/run_demo.py`` (or ``make demo``);
# ``--coarse`` gives a quick low-resolution version (the tests use it).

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


def coarse_scene(directory: Path) -> Path:
    """The same scene on a coarse mesh with few modes (for tests)."""
    text = (HERE / "scene.toml").read_text()
    text = text.replace("nx = 10, ny = 6", "nx = 4, ny = 2").replace("n_modes = 20", "n_modes = 6")
    text = text.replace("dt = 1e-3", "dt = 1e-2")
    path = directory / "scene_coarse.toml"
    path.write_text(text)
    return path


# %% [markdown]
# Both reduced models share every operator but K_G; each writes ``history.csv``,
# ``summary.json`` and ``plots/PANEL.png`` (the centre-point deflections, the paper's
# Figs. 4-5).

# %%
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--coarse", action="store_true", help="coarse mesh, 6 modes, 20 s")
    parser.add_argument("--out", type=Path, default=Path("results") / "paper_two_plates")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = coarse_scene(Path(tmp)) if args.coarse else HERE / "scene.toml"
        try:
            scene = load_scene(path)
            for model in ("linear", "kg"):
                opts = RunOptions(model=model, out=args.out / model,
                                  t_end=20.0 if args.coarse else None)
                result = run_reduced(scene, opts)
                s = result.summary
                print(f"{model:>6}: t = 0..{s['t_reached']:.3g} s, offline "
                      f"{s['wall_time_s']['offline']:.2f} s, online {s['wall_time_s']['online']:.2f} s")
                for name, peak in s["peaks"].items():
                    if name.endswith(".u3"):
                        print(f"        peak |{name}| = {peak['value']:.4g} m at t = {peak['time']:.3g} s")
                if not s["stable"]:
                    print(f"        unstable: {s['reason']}")
                print(f"        plots in {result.out / 'plots'}/")
        except FlexdynError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return exc.exit_status
    return 0


if __name__ == "__main__":
    sys.exit(main())
