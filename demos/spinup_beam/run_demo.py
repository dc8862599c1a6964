# %% [markdown]
# # The spin-up beam (Kane, Ryan & Banerjee 1987; Simo & Vu-Quoc 1988), in 3D
#
# A 10 m beam clamped on the axis of a hub spun up from rest to Omega in T = 15 s,
# theta_dot = (Omega/T)(t - (T/2 pi) sin(2 pi t/T)), then held: Omega = 4 rad/s
# (``scene.toml``, the classic case), 6 rad/s (``omega6.toml``, Simo & Vu-Quoc's example
# 5.1 and ANSYS VM258) and 10 rad/s (``omega10.toml``). The hub turns about the beam's x3
# axis, so the beam bends in the plane of rotation along x2. Its section is the 3D-stable
# equivalent of the planar benchmark's thin strip (square, same EA, EI = 14000 N m^2,
# rho A, rho I; the strip itself buckles laterally and torsionally in 3D:
# ``../extreme/thin_strip_spinup.toml``). Lowest in-plane frequency 3.798 rad/s, below
# every final spin.
#
# * ``linear``, the conventional modal model: spin softening -Omega^2 without the
#   centrifugal tension's geometric stiffness. Its stiffness loses definiteness once the
#   spin passes 3.8 rad/s, the tip runs off beyond the beam's length, and the run is
#   reported unstable (exit 3).
# * ``kg``, the paper's model: K_G from the static centrifugal solution keeps it bounded.
#   The tip lags by tenths of a metre during the spin-up and oscillates by millimetres to
#   centimetres afterwards.
# * ``nl``, the nonlinear reduced model (FORMULATION.md section 5): the stiffening comes
#   from the cubic internal force on the static corrections, and it shows the tip's axial
#   shortening, which the two models above cannot.
#
# Run: ``python demos/spinup_beam/run_demo.py [--coarse]``. The comparisons with the
# full-order model are in ``expected/``, ``expected_omega6/``, ``expected_omega10/``
# (``flexdyn compare``, the command at the top of each README).

# %%
from __future__ import annotations

import argparse
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from flexdyn.errors import FlexdynError  # noqa: E402
from flexdyn import models  # noqa: E402
from flexdyn.models.driver import RunOptions  # noqa: E402
from flexdyn.input.scene import load_scene, write_scene  # noqa: E402

SCENES = {4: "scene.toml", 6: "omega6.toml", 10: "omega10.toml"}
# the reduced models of the registry (the full one is the reference: tests/test_spinup.py)
MODELS = tuple(m.name for m in models.REGISTRY.values() if not m.capabilities.reference)


COARSE = {"panels.beam.mesh.nx": 10, "panels.beam.n_modes": 6}


def scene_path(omega: int, directory: Path, coarse: bool) -> Path:
    """The scene of final spin ``omega``; coarse: 10 elements, 6 modes, merged by the
    loader (``scene.write_scene``) and written into ``directory``, beside the runs."""
    path = HERE / SCENES[omega]
    if not coarse:
        return path
    directory.mkdir(parents=True, exist_ok=True)
    return write_scene(path, COARSE, directory / f"coarse_{path.name}")


# %%
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="the spin-up beam, the reduced models (" + ", ".join(MODELS) + ")")
    parser.add_argument("--coarse", action="store_true", help="10 elements, 6 modes")
    parser.add_argument("--omega", type=int, choices=sorted(SCENES), action="append",
                        help="final spin (rad/s); default all three")
    parser.add_argument("--out", type=Path, default=Path("results") / "spinup_beam")
    args = parser.parse_args(argv)
    try:
        for omega in args.omega or sorted(SCENES):
            scene = load_scene(scene_path(omega, args.out / f"omega{omega}", args.coarse))
            print(f"Omega = {omega} rad/s ({scene.name}):")
            for model in MODELS:
                out = args.out / f"omega{omega}" / model
                s = models.run(scene, RunOptions(model=model, out=out, quiet=True)).summary
                t, u2 = s["t_reached"], s["peaks"]["beam.tip.u2"]
                print(f"  {model:>6}: t = 0..{t:.3g} s, peak |tip u2| = {u2['value']:.3g} m "
                      f"at t = {u2['time']:.3g} s, online {s['wall_time_s']['online']:.3f} s")
                print(f"          {'stable' if s['stable'] else 'unstable: ' + s['reason']}")
                print(f"          plots in {out / 'plots'}/")
    except FlexdynError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_status
    return 0


if __name__ == "__main__":
    sys.exit(main())
