"""The ``flexdyn`` command line: mesh, modes, run, campbell, compare, converge, check, render,
init.

Bad input ends with one line naming file, key and reason (exit 2); numerical failure with
one line naming panel, time and cause (exit 3). Only MPI rank 0 prints.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from flexdyn.errors import FlexdynError, InputError

EXAMPLES = {
    "mesh": "flexdyn mesh demos/paper_two_plates/scene.toml",
    "modes": "flexdyn modes demos/paper_two_plates/scene.toml --n 6 --json",
    "run": "flexdyn run demos/spinup_beam/scene.toml --model kg --n 8 --out results/beam",
    "check": "flexdyn check demos/spinup_beam/scene.toml",
    "compare": "flexdyn compare demos/spinup_beam/scene.toml --models kg,full --modes 4,8 --t-end 3",
    "converge": "flexdyn converge demos/spinup_beam/scene.toml --model kg --levels 3 --t-end 3",
    "campbell": ("flexdyn campbell demos/spinup_beam/scene.toml --panel beam --axis 0,0,1 "
                 "--speeds 0:10:11 --plot campbell.png"),
    "render": "flexdyn render results/beam --time 10 --out beam.png",
    "init": "flexdyn init myscene",
}


def _rank() -> int:
    from flexdyn.output import world

    return world().rank


def say(text: str = "") -> None:
    if _rank() == 0:
        print(text, flush=True)


def _positive(name: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, not {text!r}")
        if not np.isfinite(value) or value <= 0:
            raise argparse.ArgumentTypeError(f"{name} must be positive and finite")
        return value
    return parse


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, not {text!r}")
    if value < 1 or value > 2000:
        raise argparse.ArgumentTypeError("the number of modes must be between 1 and 2000")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flexdyn",
        description="Flexible panels on bodies with prescribed large motion: reduced models "
                    "(Kane's equations on assumed modes, with and without motion-induced "
                    "geometric stiffness) and the full-order nonlinear finite-element model.",
        epilog="Start with: make demo (the paper's two plates). Example: " + EXAMPLES["run"],
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    def command(name: str, help_text: str, target: str = "scene", target_type=Path,
                target_help: str = "scene file (TOML)") -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_text, description=help_text,
                           epilog=f"example: {EXAMPLES.get(name, '')}")
        p.add_argument(target, type=target_type, help=target_help)
        return p

    p = command("mesh", "write the panels' gmsh meshes under meshes/")
    p.add_argument("--force", action="store_true", help="rewrite existing meshes")

    p = command("modes", "vibration modes of every panel (SLEPc)")
    p.add_argument("--n", type=_count, default=None, help="modes per panel (default: the scene's n_modes)")
    _solver_argument(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")

    _run_arguments(command("run", "simulate a scene with a reduced or the full-order model"))
    _other_commands(command)
    return parser


def _run_arguments(p: argparse.ArgumentParser) -> None:
    """``flexdyn run``'s options; the model choices are the registry's."""
    from flexdyn import models

    p.add_argument("--model", choices=models.names(), default=None,
                   help="; ".join(f"{m.name}: {m.description}" for m in models.REGISTRY.values())
                   + " (default kg; with --resume, the model that can resume)")
    p.add_argument("--n", type=_count, default=None, help="modes per panel")
    p.add_argument("--dt", type=_positive("--dt"), default=None, help="time step (s)")
    p.add_argument("--rtol", type=_positive("--rtol"), default=None,
                   help="error-controlled steps at this relative tolerance (models "
                        + ", ".join(models.names("adaptive")) + "; scene key rtol)")
    _model_options(p)
    p.add_argument("--t-end", type=_positive("--t-end"), default=None, help="end time (s)")
    p.add_argument("--output-dt", type=_positive("--output-dt"), default=None,
                   help="interval between history rows (s)")
    p.add_argument("--rho-inf", type=float, default=None, help="generalized-alpha spectral radius in [0, 1]")
    p.add_argument("--out", type=Path, default=None, help="run directory (default results/SCENE-MODEL)")
    p.add_argument("--no-cache", action="store_true", help="recompute the reduced operators")
    p.add_argument("--no-plots", action="store_true", help="skip plots/")
    p.add_argument("--fields", action="store_true", help="write the displacement field (XDMF)")
    p.add_argument("--resume", type=Path, default=None, metavar="DIR",
                   help="continue an interrupted run in DIR (models "
                        + ", ".join(models.names("resume")) + ")")
    _solver_argument(p)
    p.add_argument("--json", action="store_true", help="print summary.json on stdout")


def _solver_argument(p: argparse.ArgumentParser) -> None:
    from flexdyn.input.schema import SOLVER_METHODS

    p.add_argument("--solver", choices=SOLVER_METHODS, default="auto",
                   help="finite-element linear solves (full model's Newton steps, modal and "
                        "static solves): direct (MUMPS), iterative (Krylov + BoomerAMG), or "
                        "auto (default: direct where its factor fits in memory). PETSc options "
                        "under -flexdyn_newton_, _stiffness_, _modes_, _mass_ override")


def _model_options(p: argparse.ArgumentParser) -> None:
    """The options the registered models declare (``models.ModelOption``)."""
    from flexdyn import models

    for o in models.all_options():
        p.add_argument(o.flag, dest=o.name, type=o.parse, default=None, metavar=o.metavar,
                       help=o.help)


def model_options(args) -> dict:
    """``RunOptions.model_options`` from the parsed arguments."""
    from flexdyn import models

    return {o.name: getattr(args, o.name, None) for o in models.all_options()}


def _other_commands(command) -> None:
    """campbell, compare, check, render, init."""
    from flexdyn import models

    p = command("campbell", "natural frequencies against steady spin rate, of the models "
                "linear in q (kg, or linear with --linear); nl and full have no fixed modal "
                "frequencies (their stiffness depends on the deformation)")
    p.add_argument("--panel", required=True, help="panel name")
    p.add_argument("--axis", required=True, help="spin axis a1,a2,a3 in the panel's frame")
    p.add_argument("--speeds", required=True, help="START:STOP:COUNT (rad/s)")
    p.add_argument("--n", type=_count, default=None, help="modes")
    p.add_argument("--gyroscopic", action="store_true", help="include Coriolis coupling (quadratic eigenproblem)")
    p.add_argument("--linear", action="store_true", help="without geometric stiffness "
                   "(the same as --model linear)")
    p.add_argument("--model", choices=models.names("campbell"), default=None,
                   help="the model whose frequencies to show (default kg; nl and full have "
                        "none of their own: their stiffness depends on the deformation)")
    p.add_argument("--no-cache", action="store_true")
    p.add_argument("--json", action="store_true")
    p.add_argument("--plot", type=Path, default=None, metavar="FILE", help="write the diagram (PNG)")
    _compare_and_check(command)
    _render_and_init(command)


def _compare_and_check(command) -> None:
    from flexdyn import models

    p = command("compare", "reduced models against the full-order reference: error and cost")
    p.add_argument("--models", default="linear,kg,full",
                   help="comma-separated, of " + ", ".join(models.names())
                   + " (default linear,kg,full)")
    p.add_argument("--modes", default="4,8,16", help="mode counts, comma-separated (default 4,8,16)")
    p.add_argument("--t-end", type=_positive("--t-end"), default=None, help="end time (s)")
    p.add_argument("--dt", type=_positive("--dt"), default=None, help="time step of every model (s)")
    p.add_argument("--rtol", default=None, metavar="R1,R2,...",
                   help="tolerances of error-controlled steps, comma-separated (e.g. "
                   "1e-3,1e-4,1e-5): every model at each; the reference runs tighter than any")
    p.add_argument("--meshes", default=None, metavar="NXxNY,...|size=S,...|factor=F,...",
                   help="meshes refining in order: NXxNY,... sets every box's nx x ny (e.g. "
                   "10x6,20x12,40x24), size=S1,S2,... every drawn panel's mesh.size (e.g. "
                   "size=0.1,0.05), factor=F1,F2,... refines every panel's own mesh F times (a "
                   "box's nx, ny times F, a drawing's size over F; e.g. factor=1,2,4); every "
                   "model and full on each, full's discretization error and each model's error "
                   "against the extrapolated value beside the model error")
    p.add_argument("--out", type=Path, default=None, help="report directory (default results/SCENE-compare)")
    p.add_argument("--no-cache", action="store_true")
    _solver_argument(p)
    p.add_argument("--json", action="store_true", help="print report.json")
    _converge_arguments(command)
    p = command("check", "stability and accuracy report before a run (linear, kg, and the "
                "nl model's basis)")
    p.add_argument("--n", type=_count, default=None, help="modes per panel")
    _model_options(p)
    p.add_argument("--dt", type=_positive("--dt"), default=None, help="the step you plan to use (s)")
    p.add_argument("--run", type=Path, default=None, metavar="DIR",
                   help="a dynamic frame moves as finished run DIR of this scene recorded "
                   "it (default: from its initial state, steadily)")
    p.add_argument("--omega-max", type=_positive("--omega-max"), default=None, metavar="W",
                   help="also check every rate of a dynamic frame up to W rad/s (a hinge "
                   "about its axis, a free body about any axis), before any run")
    p.add_argument("--alpha-max", type=_positive("--alpha-max"), default=None, metavar="A",
                   help="also every angular acceleration of a dynamic frame up to A rad/s^2 "
                   "(with --omega-max: at each of its rates)")
    p.add_argument("--no-cache", action="store_true")
    _solver_argument(p)
    p.add_argument("--json", action="store_true")


def _converge_arguments(command) -> None:
    from flexdyn import models

    p = command("converge", "one model on meshes refined by 2 (every box's nx and ny times "
                "2, every drawn panel's mesh.size over 2): "
                "observed order, Richardson-extrapolated value and each level's estimated "
                "discretization error of every monitored peak and history norm")
    p.add_argument("--model", default=None,
                   help=f"one of {', '.join(models.names())} (default {models.reference().name})")
    p.add_argument("--levels", default="3", help="number of meshes, the scene's first "
                   "(default 3; 2 gives a difference, 3 or more an order)")
    p.add_argument("--t-end", type=_positive("--t-end"), default=None, help="end time (s)")
    p.add_argument("--dt", type=_positive("--dt"), default=None,
                   help="time step (s; default the scene's or the model's on level 0), kept "
                        "on every level")
    p.add_argument("--out", type=Path, default=None,
                   help="report directory (default results/SCENE-converge; levels in level-K/)")
    p.add_argument("--json", action="store_true", help="print converge.json")
    p.add_argument("--quiet", action="store_true", default=argparse.SUPPRESS,
                   help="no progress output (as flexdyn --quiet)")


def _render_and_init(command) -> None:
    """render and init (no scene argument; see SCENELESS)."""
    p = command("render", "picture (PNG) or animation (GIF) of a run's deformed panels in "
                "the inertial frame (a reduced run's fields are rebuilt from its modal "
                "coordinates when it was run without --fields)",
                target="run_dir", target_help="run directory (with summary.json and "
                "fields_*.xdmf or modal_*.npz)")
    p.add_argument("--time", type=float, default=None, help="time (s; nearest output time; "
                   "default the last)")
    p.add_argument("--scale", type=_positive("--scale"), default=None,
                   help="displacement scale (default: peak drawn as 10 %% of the largest panel)")
    p.add_argument("--out", type=Path, default=None, metavar="FILE",
                   help="FILE.png or FILE.gif (default RUN_DIR/render.png)")
    p.add_argument("--size", type=_size, default=(1024, 768), metavar="WxH",
                   help="image size in pixels (default 1024x768)")
    p.add_argument("--frames", type=_count, default=40, help="GIF frames (default 40)")
    p.add_argument("--scene", type=Path, default=None,
                   help="scene file, if the run's summary.json does not name it")
    p = command("init", "write NAME.toml, a commented template scene (a spinning hub with one "
                "panel) that runs as it is", target="name", target_type=str,
                target_help="scene name (writes NAME.toml)")


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
        if not (16 <= w <= 8192 and 16 <= h <= 8192):
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH in pixels (16..8192), not {text!r}")
    return w, h


def cmd_render(args) -> int:
    from flexdyn.reports.render import render

    out = args.out or args.run_dir / "render.png"
    if _rank() == 0:
        render(args.run_dir, out, t=args.time, scale=args.scale, size=args.size,
               frames=args.frames, scene_file=args.scene)
        if not args.quiet:
            say(f"wrote {out}")
    return 0


def cmd_init(args) -> int:
    from flexdyn.input.template import write_template

    from flexdyn.output import world

    error, path = None, None
    if _rank() == 0:  # one writer under mpirun
        try:
            path = write_template(args.name)
        except InputError as exc:
            error = (exc.where, exc.reason)
    error, path = world().bcast((error, path), root=0)
    if error is not None:
        raise InputError(*error)
    say(f"wrote {path}: edit it, then flexdyn run {path}")
    return 0


def cmd_check(args, scene) -> int:
    from flexdyn.reports.check import check_scene, format_report
    from flexdyn.reports.check_motion import Bound

    bound = None
    if args.omega_max is not None or args.alpha_max is not None:
        bound = Bound(args.omega_max or 0.0, args.alpha_max or 0.0)
    report = check_scene(scene, n=args.n, use_cache=not args.no_cache, dt=args.dt or scene.dt,
                         model_options=model_options(args), solver=args.solver,
                         run_dir=args.run, bound=bound)
    say(json.dumps(report, indent=2) if args.json else format_report(report))
    return 0


def cmd_compare(args, scene) -> int:
    from flexdyn import models as registry
    from flexdyn.reports.compare import compare

    models = [m.strip() for m in args.models.split(",") if m.strip()]
    if not models:
        raise InputError("--models", "no model given")
    for m in models:
        registry.get(m, "--models")
    try:
        counts = [int(x) for x in args.modes.split(",")]
        if not counts or min(counts) < 1:
            raise ValueError
    except ValueError:
        raise InputError("--modes", "expected positive whole numbers, comma-separated")
    from flexdyn.reports.sweep import parse_values
    rtols = parse_values(args.rtol, "--rtol") if args.rtol is not None else None
    out = args.out or Path("results") / f"{scene.name}-compare"
    options = dict(t_end=args.t_end, dt=args.dt, rtols=rtols, use_cache=not args.no_cache,
                   quiet=args.quiet or args.json, solver=args.solver)
    if args.meshes is not None:
        from flexdyn.reports.mesh_sweep import compare_meshes, parse_meshes
        report = compare_meshes(scene, parse_meshes(args.meshes), models, counts, out, **options)
    else:
        report = compare(scene, models, counts, out, **options)
    if args.json:
        say(json.dumps(report, indent=2))
    else:
        from flexdyn.reports.compare import report_markdown
        if args.meshes is None:
            say(report_markdown(report))
        elif _rank() == 0:
            say((out / "report.md").read_text())
        say(f"report in {out}/ (report.md, report.json, error_vs_runtime.png, "
            + ("mesh-LABEL/)" if args.meshes else "overlays/)"))
    return 0


def cmd_converge(args, scene) -> int:
    from flexdyn import models
    from flexdyn.reports.converge import converge, parse_levels, report_markdown

    levels = parse_levels(args.levels)
    model = models.get(args.model or models.reference().name, "--model").name
    out = args.out or Path("results") / f"{scene.name}-converge"
    report = converge(scene.path, model, levels, out, t_end=args.t_end, dt=args.dt,
                      quiet=args.quiet or args.json)
    if args.json:
        say(json.dumps(report, indent=2))
    else:
        say(report_markdown(report))
        say(f"report in {out}/ (converge.md, converge.json, converge.png, level-K/)")
    if report["status"] and _rank() == 0:
        print(f"flexdyn: error: {report['reason']}", file=sys.stderr, flush=True)
    return report["status"]


def cmd_mesh(args, scene) -> int:
    from flexdyn.fem.mesh import write_mesh

    if _rank() == 0:
        for panel in scene.panels.values():
            path = write_mesh(panel, force=args.force)
            say(f"{panel.name}: {path}")
    return 0


def cmd_modes(args, scene) -> int:
    from flexdyn.fem.modes import build_panel_model, solve_modes

    result = {}
    for panel in scene.panels.values():
        n = args.n or panel.n_modes
        model = build_panel_model(panel, solver=args.solver)
        modes = solve_modes(model, n)
        result[panel.name] = {"frequencies_hz": modes.frequencies_hz.tolist(),
                              "n_dofs": modes.n_dofs,
                              "residuals": modes.residuals.tolist(),
                              # Rayleigh modal damping ratios (FORMULATION.md section 8)
                              "damping_ratios": panel.damping.ratios(
                                  np.sqrt(modes.eigenvalues)).tolist()}
    if args.json:
        say(json.dumps({"panels": {k: {"frequencies_hz": v["frequencies_hz"], "n_dofs": v["n_dofs"],
                                       "damping_ratios": v["damping_ratios"]}
                                   for k, v in result.items()}}))
        return 0
    for name, r in result.items():
        say(f"panel {name}: {r['n_dofs']} dofs")
        say(f"  {'mode':>4}  {'f (Hz)':>12}  {'omega (rad/s)':>14}  {'residual':>9}  {'zeta':>9}")
        for i, (f, res, z) in enumerate(zip(r["frequencies_hz"], r["residuals"],
                                            r["damping_ratios"])):
            say(f"  {i + 1:>4}  {f:12.6g}  {2 * np.pi * f:14.6g}  {res:9.2e}  {z:9.3g}")
    return 0


def cmd_run(args, scene) -> int:
    from flexdyn import models
    from flexdyn.models.driver import RunOptions

    if args.rho_inf is not None and not 0 <= args.rho_inf <= 1:
        raise InputError("--rho-inf", "must lie in [0, 1]")
    model = args.model or (models.resumable().name if args.resume else "kg")
    opts = RunOptions(model=model, n=args.n, dt=args.dt, t_end=args.t_end, out=args.out,
                      use_cache=not args.no_cache, rho_inf=args.rho_inf,
                      output_dt=args.output_dt, quiet=args.quiet or args.json,
                      plots=not args.no_plots, fields=args.fields, rtol=args.rtol,
                      model_options=model_options(args), solver=args.solver)
    result = models.run(scene, opts, resume=args.resume)
    s = result.summary
    if args.json:
        say(json.dumps(s, indent=2))
    else:
        say(f"{scene.name}: model {s['model']}, t = 0..{s['t_reached']:.4g} s, dt = {s['dt']:.4g} s, "
            f"offline {s['wall_time_s']['offline']:.3g} s, online {s['wall_time_s']['online']:.3g} s")
        for w in s.get("warnings", []):
            say(f"warning: {w}")
        if not s["stable"]:
            say(f"stopped: {s['reason']}")
        say(f"results in {result.out}/ (history.csv, summary.json, plots/)")
    if not s["stable"] and _rank() == 0:
        print(f"flexdyn: error: {s['reason']}", file=sys.stderr, flush=True)
    return result.status


def cmd_campbell(args, scene) -> int:
    from flexdyn.reports.campbell import campbell, needed_cases, parse_speeds
    from flexdyn.models.modal_operators import reduced_operators
    from flexdyn.plots import plot_campbell

    panel = scene.panels.get(args.panel)
    if panel is None:
        raise InputError("--panel", f"no panel {args.panel!r} in {scene.path} "
                         f"(panels: {', '.join(scene.panels)})")
    try:
        axis = np.array([float(x) for x in args.axis.split(",")])
        if axis.shape != (3,) or not np.isfinite(axis).all() or np.linalg.norm(axis) == 0:
            raise ValueError
    except ValueError:
        raise InputError("--axis", "expected three numbers a1,a2,a3, not all zero")
    try:
        speeds = parse_speeds(args.speeds)
    except ValueError as exc:
        raise InputError("--speeds", str(exc))
    linear = args.linear or args.model == "linear"
    cases = () if linear else needed_cases(panel, axis)
    red = reduced_operators(panel, args.n or panel.n_modes, cases, use_cache=not args.no_cache)
    freqs = campbell(red, panel, axis, speeds, gyroscopic=args.gyroscopic, with_kg=not linear)
    result = {"panel": panel.name, "axis": axis.tolist(), "speeds": speeds.tolist(),
              "frequencies_hz": freqs.tolist()}
    if args.plot and _rank() == 0:
        plot_campbell(speeds, freqs, args.plot, title=f"{scene.name}: panel {panel.name}")
    if args.json:
        say(json.dumps(result))
    else:
        say(f"panel {panel.name}, spin axis {axis.tolist()} (frame), frequencies in Hz")
        for Om, row in zip(speeds, freqs):
            say(f"  {Om:8.4g} rad/s: " + " ".join(f"{f:9.4g}" for f in row))
    return 0


COMMANDS = {"mesh": cmd_mesh, "modes": cmd_modes, "run": cmd_run, "campbell": cmd_campbell,
            "compare": cmd_compare, "converge": cmd_converge, "check": cmd_check,
            "render": cmd_render, "init": cmd_init}
SCENELESS = ("render", "init")  # commands whose argument is not a scene file


def main(argv: list[str] | None = None) -> int:
    import warnings

    # non-finite values are detected and reported explicitly; numpy's warnings are noise
    np.seterr(all="ignore")
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        from flexdyn.input.scene import load_scene

        if args.command in SCENELESS:
            status = COMMANDS[args.command](args)
        else:
            scene = load_scene(args.scene)
            status = COMMANDS[args.command](args, scene)
    except FlexdynError as exc:
        if isinstance(exc, InputError):
            from flexdyn.output import discard_unused_dirs
            discard_unused_dirs()
        if _rank() == 0:
            print(f"flexdyn: error: {exc}", file=sys.stderr, flush=True)
        return exc.exit_status
    except KeyboardInterrupt:
        if _rank() == 0:
            print("flexdyn: interrupted; output written so far is kept", file=sys.stderr)
        return 130
    return status


if __name__ == "__main__":
    sys.exit(main())
