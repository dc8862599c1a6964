# %% [markdown]
# # The paper's two plates (Yang, Zhang, Song & Chen 2006), every model over 80 s
#
# Two aluminium plates, 2.0 m x 1.2 m x 2 mm (E = 70 GPa, rho = 2766 kg/m^3, nu = 0.3, our
# choice), with prescribed motion for 80 s. The paper gives "the angular velocities of the
# plates relative to the inertial frame"; our reading (``scene.toml`` beside this file, and
# ``../../../shared/FORMULATION.md``, top) is two independent drives:
#
# * each plate is clamped along its 1.2 m edge to a hub turning about that edge's line (the
#   panel's x2 axis); the hubs stand side by side, 1.6 m apart;
# * plate 1's hub turns at a constant 4 rad/s;
# * plate 2's hub turns at the paper's formula as written over all 80 s,
#   theta_dot = 0.1 (t - (20/pi) sin(pi t / 20)) rad/s (0 to 8 rad/s, angular acceleration
#   0.1 (1 - cos(pi t / 20)): two bursts of 0.2 rad/s^2, at 20 and 60 s).
#
# Why: plate 1 then carries only its centrifugal tension, in its own plane, and stays flat;
# plate 2 is pushed out of plane by its angular acceleration and stiffened by its spin: it
# deflects by centimetres in two humps, far more than plate 1, as the paper says. The
# alternatives are scenes beside this one: ``chained.toml`` (plate 2 hinged at plate 1's
# free edge, which the hub's 32 m/s^2 centripetal acceleration crushes: the buckling
# diagnosis) and ``concentric.toml`` (plate 2's hub carried by plate 1's, the rates adding).
#
# The reduced equations (FORMULATION.md section 4) are
#
#     q'' + G(t) q' + [K_r + K_alpha(t) + K_omega(t) + K_G(t)] q = Q(t).
#
# Without K_G (``linear``) the spin softening -Omega^2 wins over the plates' first bending
# frequency, 2.65 rad/s: plate 1 diverges from the start, plate 2 once its spin passes it
# (about 23 s), and each is reported unstable where its response leaves the model's range.
# With K_G (``kg``) both stay bounded. ``full`` is the nonlinear finite-element model, the
# reference; ``nl`` (FORMULATION.md section 5) runs when this installation has it.
#
# Run: ``python demos/paper_two_plates/run_demo.py`` (or ``make demo``, a few minutes, the
# full model most of it); ``--coarse`` is a quick low-resolution version (the tests use it).
# It prints one table (per model: stable or where and why not, the peak centre deflection
# of each plate, its error against ``full``, wall time) and writes, under ``--out``:
# ``fig4_plate1_center.png`` and ``fig5_plate2_center.png`` (the paper's Figs. 4-5, every
# model overlaid), ``report.md`` / ``report.json`` / ``error_vs_runtime.png`` (error
# against run time), ``table.md`` and one run directory per model.

# %%
from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from flexdyn import models  # noqa: E402
from flexdyn.reports.compare import report_models, verdict_cell  # noqa: E402
from flexdyn.errors import FlexdynError  # noqa: E402
from flexdyn.models.driver import RunOptions  # noqa: E402
from flexdyn.input.scene import load_scene, write_scene  # noqa: E402

MODELS = models.names()  # every registered model, in table order
DT = 0.02               # s: every model's step (see run_model)
MONITOR, DEFLECTION = "center", "u3"     # the paper plots the plates' centre deflection
COARSE_T_END = 12.0     # s: the coarse version's horizon (every model)
# The converged answer every model's peak is also judged against: plate 2's peak centre
# u3 (m, in the first hump, t ~ 19 s) with the mesh refined to convergence, from the
# sequences Q2 10 x 6 / 20 x 12 / 40 x 24 and Q3 8 x 4 / 16 x 8 / 10 x 6 / 20 x 12 of kg
# (Richardson, both 2.112 cm) and full / kg on the finer meshes (0.9792-0.9795); README,
# "Elements of thin panels"; `bench/bench_elements.py --dynamic` reruns them. kg's own
# converged peak is 2.112 cm: its error against it is its discretization error.
CONVERGED = {"plate2": {"full": 2.068e-2, "kg": 2.112e-2}}
# nl's modal derivatives: on the 8 x 4 cubic mesh the 2 mm plate's membrane needs 20 to
# relax (peak over 0-25 s 1.0 % below full with the default 10, 0.19 % with 20)
NL_MODAL_DERIVATIVES = 20


def coarse_scene(directory: Path) -> Path:
    """The same scene on a coarse mesh with few modes (for tests), merged by the loader
    (``scene.write_scene``) and written into ``directory``, where the runs name it."""
    coarse = {f"panels.{p}.{k}": v for p in ("plate1", "plate2")
              for k, v in (("mesh.nx", 8), ("mesh.ny", 4), ("mesh.order", 2), ("n_modes", 6))}
    return write_scene(HERE / "scene.toml", coarse, directory / "scene_coarse.toml")


# %% [markdown]
# Each model runs over the whole horizon into its own directory (``history.csv``,
# ``summary.json``, ``plots/``); a panel that fails stops alone, with its reason, and the
# other runs on. Every model takes the same fixed 20 ms steps, not the scene's 1 ms: the
# plates respond at 2.65 rad/s and slower, so the step error there is ~2e-4 of the
# deflection in kg and ~1e-5 in nl and full (measured against 1 ms runs), far below the
# differences between the models, and the table compares models, not steps. (Plate 1
# starts at 4 rad/s from rest: nl's own error-controlled steps would resolve the undamped
# axial ringing that start excites, which fixed steps damp numerically; README, nl.)

# %%
def run_model(scene, model: str, out: Path, t_end: float | None):
    """Run one model at the demo's step ``DT``; its ``RunResult``. ``nl`` takes
    ``NL_MODAL_DERIVATIVES`` modal derivatives."""
    opts = RunOptions(model=model, out=out / model, t_end=t_end, quiet=True, dt=DT,
                      model_options={"modal_derivatives": NL_MODAL_DERIVATIVES})
    return models.run(scene, opts)


def status(summary: dict) -> str:
    """"stable", or which panels stopped where."""
    bad = [f"{p} unstable from t = {s['t_reached']:.3g} s"
           for p, s in summary["panels"].items() if not s["stable"]]
    return "; ".join(bad) or "stable"


def converged_cell(summary: dict, panel: str) -> str:
    """A model's peak against the converged full model's (CONVERGED), signed."""
    if not summary["panels"][panel]["stable"]:
        return "-"
    peak = abs(summary["peaks"][f"{panel}.{MONITOR}.{DEFLECTION}"]["value"])
    return f"{100 * (peak / CONVERGED[panel]['full'] - 1):+.2f} %"


def converged_note() -> str:
    """What the converged column means, and how far this mesh's full is from it."""
    lines = []
    for panel, ref in CONVERGED.items():
        lines.append(f"Converged answer ({panel}, peak {MONITOR} {DEFLECTION}): full "
                     f"{ref['full']:.4g} m, kg {ref['kg']:.4g} m, extrapolated from refined "
                     "meshes (README, \"Elements of thin panels\"). The model errors (vs full) "
                     "are measured on this scene's mesh; the last column adds the mesh's "
                     "own discretization error.")
    return "\n".join(lines)


def table(results: dict, entries: dict, panels: list[str], converged: dict) -> str:
    """The demo's table (markdown): per model its status, each plate's peak centre
    deflection and its error against full, its peak against the ``converged`` answer
    (panels in it), and the wall time."""
    head = ["model", "status"] + [x for p in panels for x in (
        f"{p} peak {MONITOR} {DEFLECTION} (m)", f"{p} vs full")] + [
        f"{p} peak vs converged full" for p in panels if p in converged] + [
        "wall time (s): offline + online"]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for model, res in results.items():
        s = res.summary
        peaks = [f"{s['peaks'][f'{p}.{MONITOR}.{DEFLECTION}']['value']:.4g} at "
                 f"{s['peaks'][f'{p}.{MONITOR}.{DEFLECTION}']['time']:.3g} s"
                 if s["panels"][p]["stable"] else "-" for p in panels]
        errors = ["reference" if model == models.reference().name else
                  verdict_cell(entries[model]["monitors"].get(f"{p}.{MONITOR}"))
                  if model in entries else "-" for p in panels]
        w = s["wall_time_s"]
        cells = [x for pair in zip(peaks, errors) for x in pair] + [
            converged_cell(s, p) for p in panels if p in converged]
        lines.append("| " + " | ".join([model, status(s)] + cells + [
            f"{w['offline']:.3g} + {w['online']:.3g}"]) + " |")
    return "\n".join(lines) + "\n"


# %% [markdown]
# The reduced runs are then judged against ``full`` (``flexdyn.reports.compare``: each monitor's
# dominant component on its own panel, relative L2 error over the history) and drawn over
# it: the paper's Figs. 4-5.

# %%
def report(scene, results: dict, out: Path) -> dict:
    """report.md/json, error_vs_runtime.png, Figs. 4-5; the reduced models' entries."""
    entries, figures = report_models(scene, results, out, MONITOR, DEFLECTION)
    for i, (panel, path) in enumerate(figures.items()):
        shutil.copyfile(path, out / f"fig{4 + i}_{panel}_{MONITOR}.png")
    return entries


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="the paper's two plates, every model")
    parser.add_argument("--coarse", action="store_true",
                        help=f"8 x 4 quadratic elements, 6 modes, {COARSE_T_END:g} s (for tests)")
    parser.add_argument("--out", type=Path, default=Path("results") / "paper_two_plates")
    parser.add_argument("--t-end", type=float, default=None, help="end time (s)")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    t_end = args.t_end or (COARSE_T_END if args.coarse else None)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        # the coarse scene stays beside the runs, which name it (flexdyn render needs it)
        scene = load_scene(coarse_scene(args.out) if args.coarse else HERE / "scene.toml")
        results = {}
        for model in MODELS:
            results[model] = res = run_model(scene, model, args.out, t_end)
            w = res.summary["wall_time_s"]
            print(f"{model}: t = 0..{res.summary['t_reached']:.4g} s, {status(res.summary)}, "
                  f"offline {w['offline']:.3g} s, online {w['online']:.3g} s; "
                  f"plots in {res.out / 'plots'}/", flush=True)
        entries = report(scene, results, args.out)
    except (FlexdynError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return getattr(exc, "exit_status", 2)
    # the converged peak is the first hump's (t ~ 19 s): judged on runs that reach 25 s
    converged = CONVERGED if not args.coarse and (t_end or scene.t_end) >= 25.0 else {}
    text = table(results, entries, list(scene.panels), converged)
    if converged:
        text += "\n" + converged_note() + "\n"
    (args.out / "table.md").write_text(text)
    print("\n" + text)
    for model, res in results.items():
        if not res.summary["stable"]:
            print(f"{model}: {res.summary['reason']}\n")
    figures = ", ".join(str(p) for p in sorted(args.out.glob("fig*.png")))
    print(f"Figs. 4-5: {figures}; report: {args.out / 'report.md'}")
    print(f"demo wall time {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
