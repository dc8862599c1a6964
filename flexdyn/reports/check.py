"""``flexdyn check``: stability and accuracy report of a scene before a run.

Per panel: the lowest eigenvalue of the symmetric effective stiffness over [0, t_end]
with and without K_G, the spin rate about the panel's main spin axis at which the model
without K_G loses definiteness, the step that resolves the retained modes, the elements'
shape (aspect ratio and smallest scaled Jacobian: a box's from its dimensions, a drawing's
from its mesh), and the residual norms of the modal and static solves; with warnings for
anything that will spoil a result. The mesh's discretization error is estimated from one
refinement (a box's nx and ny doubled, a drawing's mesh.size halved): the change of the
lowest frequencies. A dynamic frame's motion is its initial state's, a run's
(``--run DIR``), and/or every state of a bound on its rates (``--omega-max``,
``--alpha-max``): :mod:`flexdyn.reports.check_motion`.
"""

from __future__ import annotations

import numpy as np

from dataclasses import asdict

from flexdyn.fem import mesh as fem_mesh
from flexdyn.fem.mesh import element_quality, mesh_text, refinement, refinement_text
from flexdyn.kinematics.carrier import initial_scene
from flexdyn.kinematics.motion import MotionScalars, active_scalars, panel_motion
from flexdyn.models.modal_operators import reduced_operators
from flexdyn.models.modal_system import ReducedSystem, definiteness, indefinite_floor
from flexdyn.input.scene import Scene
from flexdyn.errors import InputError
from flexdyn.reports.check_motion import Bound, BoundSamples, carrier_of, lowest, \
    run_motion, spin_axes


def critical_spin(red, axis: np.ndarray) -> float | None:
    """Smallest steady spin about ``axis`` (panel components) at which the model without
    K_G, K_r + Omega^2 K_omega, loses definiteness; None if spin softening never wins."""
    w = np.asarray(axis, float) / np.linalg.norm(axis)
    s = MotionScalars.of(np.zeros(3), np.zeros(3), w)
    _, K, _ = ReducedSystem(red, None, None, False).operators(w[None, :], s)
    Kw = K[0] - np.diag(red.eigenvalues)
    Kw = 0.5 * (Kw + Kw.T)
    lam = np.linalg.eigvals(np.linalg.solve(np.diag(red.eigenvalues), -Kw)).real
    top = lam.max()
    return float(1 / np.sqrt(top)) if top > 0 else None


def check_scene(scene: Scene, n: int | None = None, use_cache: bool = True,
                dt: float | None = None, model_options: dict | None = None,
                solver: str = "auto", run_dir=None, bound: Bound | None = None) -> dict:
    """Per panel: the stiffness's definiteness with and without K_G over the run, the step
    that resolves the modes, mesh and solver quality, and the nl model's basis
    (:func:`nl_view`); the warnings they give. A dynamic frame moves as run ``run_dir``
    recorded it, else from its initial state; ``bound``: also at every state it allows."""
    report = {"scene": scene.name, "t_end": scene.t_end, "panels": {}, "warnings": [],
              "motion": {}}
    cases_of = {p.name: active_scalars(scene, p, scene.t_end) for p in scene.panels.values()}
    dynamic = scene
    scene, t_end = _dynamic_motion(scene, run_dir, bound, report)
    report["t_end"] = t_end
    for panel in scene.panels.values():
        cases = cases_of[panel.name]
        red = reduced_operators(panel, n or panel.n_modes, cases, use_cache=use_cache,
                                solver=solver)
        with_kg = definiteness(ReducedSystem(red, scene, panel, True), t_end)
        without = definiteness(ReducedSystem(red, scene, panel, False), t_end)
        entry = _panel_entry(scene, panel, red, cases, with_kg, without, t_end)
        entry["mesh_error"] = mesh_error_estimate(scene, panel, red, cases,
                                                  entry["time_of_peak_spin"], use_cache, solver)
        entry["nl"] = nl_view(panel, red.n, cases, model_options or {})
        entry["warnings"] = _panel_warnings(panel, red, entry, with_kg, without, dt)
        if bound is not None and carrier_of(dynamic, panel.name):
            entry["bound"] = bound_entry(dynamic, panel, red, bound, t_end)
            entry["warnings"] += _bound_warnings(panel, entry["bound"])
        report["panels"][panel.name] = entry
        report["warnings"] += entry["warnings"]
    return report


def _dynamic_motion(scene: Scene, run_dir, bound: Bound | None, report: dict):
    """The scene with its dynamic frames prescribed (as run ``run_dir`` recorded them, else
    moving steadily from their initial state) and the time it is checked over; what the
    report says of it."""
    kinds = {f: "free body" if scene.frames[f].is_free else "torque-driven hinge"
             for f in scene.dynamic_frames}
    if bound is not None and not kinds:
        raise InputError("--omega-max", "the scene has no dynamic frame: its motion is "
                         "prescribed and checked as given (drop --omega-max, --alpha-max)")
    if run_dir is not None:
        run = run_motion(scene, run_dir)
        report["motion"] = {f: dict(run.info, kind=k, source="run") for f, k in kinds.items()}
        report["warnings"] += run.warnings
        return run.scene, run.t_end
    report["motion"] = {f: {"kind": k, "source": "initial state"} for f, k in kinds.items()}
    if bound is None:
        report["warnings"] += [
            f"frames.{f}: its motion follows from dynamics (a {k}), so it is known only "
            "after a run; the stiffness is checked at its initial state, moving steadily "
            "(give --run DIR for a run's motion, or --omega-max W for a bound on its rates), "
            "and the K_G load cases cover every motion its freedom allows"
            for f, k in kinds.items()]
    return initial_scene(scene, scene.t_end), scene.t_end


def bound_entry(scene: Scene, panel, red, bound: Bound, t_end: float) -> dict:
    """The lowest eigenvalue of the effective stiffness with and without K_G over every
    state the bound allows the panel's dynamic frame (``check_motion.BoundSamples``), and
    the lowest spin of the frame alone at which the model without K_G loses definiteness
    (about a hinge's axis; the worst of a free body's sampled directions)."""
    frame = carrier_of(scene, panel.name)
    samples = BoundSamples(scene, frame, panel, red, bound, t_end)
    spins = [(critical_spin(red, a), a) for a in spin_axes(samples)]
    spins = [c for c in spins if c[0] is not None]
    crit = min(spins, key=lambda c: c[0]) if spins else (None, None)
    floor = indefinite_floor(red)
    kg, linear = lowest(samples, True), lowest(samples, False)
    return {"frame": frame, "omega_max": bound.omega_max, "alpha_max": bound.alpha_max,
            "bound": bound.text(), "kind": "free body" if samples.free else "hinge",
            "states": len(samples.values), "times": len(samples.times),
            "kg": dict(kg, definite=bool(kg["min_eigenvalue"] >= floor)),
            "linear": dict(linear, definite=bool(linear["min_eigenvalue"] >= floor)),
            "critical_spin_linear_rad_s": crit[0],
            "critical_axis_panel": None if crit[1] is None else
            (crit[1] / np.linalg.norm(crit[1])).tolist()}


def _bound_warnings(panel, b: dict) -> list:
    """What :func:`bound_entry` warns about: a stiffness indefinite at a state of the bound."""
    out, where = [], f"with frame {b['frame']} within {b['bound']}"
    if not b["kg"]["definite"]:
        out.append(f"panel {panel.name}: {where}, the effective stiffness with K_G is "
                   f"indefinite at {b['kg']['state_text']} (lowest eigenvalue "
                   f"{b['kg']['min_eigenvalue']:.4g} (rad/s)^2, mode {b['kg']['mode'] + 1}): "
                   "the motion-induced loads overcome its stiffness (loaded past buckling, or "
                   "spun faster than a frequency that K_G does not raise)")
    if not b["linear"]["definite"]:
        crit = b["critical_spin_linear_rad_s"]
        about = "its axis" if b["kind"] == "hinge" else "the worst axis"
        out.append(f"panel {panel.name}: {where}, the effective stiffness without K_G is "
                   f"indefinite at {b['linear']['state_text']} (lowest eigenvalue "
                   f"{b['linear']['min_eigenvalue']:.4g} (rad/s)^2)"
                   + (f", above a spin of {crit:.4g} rad/s about {about}" if crit else "")
                   + ": no geometric stiffness is included (use --model kg)")
    return out


MESH_ERROR_MODES = 3      # the frequencies whose change under refinement estimates the error
MESH_ERROR_WARNING = 1e-2
SOLID_ASPECT_WARNING = 20.0
SCALED_JACOBIAN_WARNING = 0.1   # below: nearly flat (or tangled) cells


def refined(panel):
    """The panel on its mesh refined by 2 in the plane (``fem.mesh.refined``: a box's nx,
    ny doubled, a drawing's size halved; as ``converge``)."""
    return fem_mesh.refined(panel, 2)


def spun_frequency(scene, panel, red, t_peak: float | None) -> float | None:
    """The lowest frequency (rad/s) of the stiffness with K_G at the run's peak spin (time
    ``t_peak``; None: no spin), which carries the motion-induced stress, whose
    singularities at the clamp's corners converge more slowly than the frequencies at rest."""
    if t_peak is None:
        return None
    K = ReducedSystem(red, scene, panel, True).stiffness(np.array([t_peak]))[0]
    low = float(np.linalg.eigvalsh(0.5 * (K + K.T))[0])
    return float(np.sqrt(low)) if low > 0 else None


def mesh_error_estimate(scene, panel, red, cases: tuple, t_peak: float | None,
                        use_cache: bool = True, solver: str = "auto") -> dict:
    """The lowest frequencies, at rest and (with K_G) at the peak spin, on the panel's mesh
    and on one refinement: their largest relative change estimates the mesh's
    discretization error (FORMULATION.md section 11: with an observed order p >= 1 the
    coarse mesh's error is 1 to 2 times it). A drawing given as a .msh file cannot be
    refined: ``estimate`` None and the ``reason``."""
    k = min(MESH_ERROR_MODES, red.n)
    try:
        keys = refinement(panel, 2)
    except ValueError as err:
        return {"refined_mesh": None, "refined_text": None, "modes": k,
                "estimate": None, "reason": str(err)}
    if panel.geometry is not None:
        cells = (element_quality(panel).cells, element_quality(refined(panel)).cells)
        if cells[0] == cells[1]:
            return {"refined_mesh": keys, "refined_text": refinement_text(keys), "modes": k,
                    "estimate": None, "reason": f"{refinement_text(keys)} gives the same mesh "
                    f"({cells[0]} cells: the drawing fixes its node counts, e.g. transfinite "
                    "curves); refine the drawing itself"}
    fine = reduced_operators(refined(panel), red.n, cases, use_cache=use_cache, solver=solver)
    f0, f1 = red.frequencies_hz[:k], fine.frequencies_hz[:k]
    change = np.abs(f0 - f1) / f1
    spun = (spun_frequency(scene, panel, red, t_peak), spun_frequency(scene, panel, fine, t_peak))
    spun_change = abs(spun[0] - spun[1]) / spun[1] if None not in spun else None
    estimate = max([float(change.max())] + ([spun_change] if spun_change is not None else []))
    return {"refined_mesh": [keys["nx"], keys["ny"]] if "nx" in keys else keys,
            "refined_text": refinement_text(keys), "modes": k,
            "frequency_change": change.tolist(), "spun_frequency_rad_s": list(spun),
            "spun_frequency_change": spun_change, "estimate": estimate}


def _panel_entry(scene, panel, red, cases, with_kg, without, t_end: float) -> dict:
    """The numbers of one panel's report."""
    t = np.linspace(0, t_end, 2001)
    omega = panel_motion(scene, panel, t).omega
    i = int(np.argmax(np.linalg.norm(omega, axis=1)))
    spin_max = float(np.linalg.norm(omega[i]))
    axis = omega[i] / spin_max if spin_max > 0 else None
    w_max = float(np.sqrt(red.eigenvalues.max()))
    quality = element_quality(panel)
    return {
        "n_modes": red.n, "load_cases": list(cases),
        "frequencies_hz": red.frequencies_hz.tolist(),
        "min_eigenvalue_kg": with_kg.min_eigenvalue, "time_of_min_kg": with_kg.time_of_min,
        "min_eigenvalue_linear": without.min_eigenvalue,
        "time_of_min_linear": without.time_of_min,
        "first_negative_kg": with_kg.first_negative,
        "first_negative_linear": without.first_negative,
        "max_spin_rad_s": spin_max,
        "time_of_peak_spin": float(t[i]) if spin_max > 0 else None,
        "spin_axis": axis.tolist() if axis is not None else None,
        "critical_spin_linear_rad_s": critical_spin(red, axis) if axis is not None else None,
        "dt_resolving_modes": 2 * np.pi / w_max / 20,
        "element_aspect_ratio": quality.aspect_ratio,
        "element_quality": dict(asdict(quality), measured="box dimensions"
                                if panel.geometry is None else "mesh file"),
        "mesh": mesh_text(panel.mesh),
        "modal_residual_max": float(np.max(red.modal_residuals)),
        "static_residuals": red.static_residuals,
    }


def _panel_warnings(panel, red, entry: dict, with_kg, without, dt: float | None) -> list:
    """What the numbers of :func:`_panel_entry` warn about."""
    warnings = []
    resolving_dt, aspect = entry["dt_resolving_modes"], entry["element_aspect_ratio"]
    if not with_kg.definite:
        warnings.append(with_kg.message(red.eigenvalues))
    if not without.definite:
        warnings.append(without.message(red.eigenvalues) + " (use --model kg)")
    if dt is not None and dt > resolving_dt:
        warnings.append(f"panel {panel.name}: dt = {dt:.3g} s does not resolve mode {red.n} "
                        f"(needs <= {resolving_dt:.3g} s); rho_inf damps what it misses")
    drawn = panel.geometry is not None
    refine = "lower mesh.size" if drawn else "refine nx/ny"
    if panel.mesh.element == "solid" and aspect > SOLID_ASPECT_WARNING:
        cure = (f"{refine} towards the thickness" if drawn and panel.geometry.kind == "solid"
                else f"use element = \"sri\", or {refine}")
        warnings.append(f"panel {panel.name}: element aspect ratio {aspect:.0f} > "
                        f"{SOLID_ASPECT_WARNING:g} with element = \"solid\": the transverse "
                        f"shear locks ({cure})")
    jacobian = entry["element_quality"]["min_scaled_jacobian"]
    if jacobian < SCALED_JACOBIAN_WARNING:
        warnings.append(f"panel {panel.name}: a cell's scaled Jacobian is {jacobian:.2g} < "
                        f"{SCALED_JACOBIAN_WARNING:g} (a nearly flat or tangled cell, "
                        f"{entry['element_quality']['cells']} cells): its stiffness and stresses "
                        "are poor (change mesh.size, or the drawing's mesh options)")
    error = entry["mesh_error"]
    if error["estimate"] is not None and error["estimate"] > MESH_ERROR_WARNING:
        how = "mesh.size is halved" if drawn else "nx, ny are doubled"
        warnings.append(f"panel {panel.name}: the lowest frequencies (at rest and spun with "
                        f"K_G) change by up to {100 * error['estimate']:.2g} % when {how}: the "
                        "mesh is far from converged (refine it, raise mesh.order, or see "
                        "flexdyn converge)")
    if entry["modal_residual_max"] > 1e-4:
        warnings.append(f"panel {panel.name}: modal residual {entry['modal_residual_max']:.2g} "
                        "(ill-conditioned stiffness: very thin panel)")
    return warnings


def nl_view(panel, n: int, cases: tuple, model_options: dict) -> dict:
    """The nl model's basis for this panel: n modes, the static corrections of the active
    load cases, the modal derivatives (``--modal-derivatives``); its size after the
    near-dependent vectors are dropped when the basis is cached already (else an upper
    bound: building it is the nl model's offline stage)."""
    from dataclasses import asdict

    from flexdyn.models.driver import RunOptions
    from flexdyn.models.nl_basis import BasisOptions, basis_key, basis_path, load_basis

    options = BasisOptions.of_run(RunOptions(model="nl", model_options=model_options))
    view = {"vibration_modes": n, "static_corrections": len(cases),
            "modal_derivatives": options.modal_derivatives, "options": asdict(options),
            "size_at_most": n + len(cases) + options.modal_derivatives, "cached": False}
    path = basis_path(panel, basis_key(panel, n, cases, options))
    if path.exists():
        try:
            report = load_basis(path).report
        except (OSError, ValueError, KeyError):
            return view
        view.update(cached=True, size=report["size"], dropped=len(report["dropped"]),
                    static_corrections=len(report["static_corrections"]),
                    modal_derivatives=len(report["modal_derivatives"]))
    return view


def _nl_line(v: dict) -> str:
    parts = (f"{v['vibration_modes']} modes + {v['static_corrections']} static corrections + "
             f"{v['modal_derivatives']} modal derivatives")
    if v["cached"]:
        return f"{v['size']} vectors ({parts}, {v['dropped']} dropped; cached)"
    return f"at most {v['size_at_most']} vectors ({parts}; built by the first nl run)"


def _error_text(e: dict) -> str:
    err = e["mesh_error"]
    if err["estimate"] is None:
        return f"not estimated: {err['reason']}"
    return f"{100 * err['estimate']:.2g} % (against {err['refined_text']})"


def _motion_line(frame: str, m: dict) -> str:
    if m["source"] == "run":
        return (f"frame {frame} ({m['kind']}): the motion run {m['run']} recorded (model "
                f"{m['model']}, 0..{m['t_recorded']:.4g} s, {m['rows']} rows)")
    return f"frame {frame} ({m['kind']}): its initial state, moving steadily"


def _bound_lines(b: dict) -> list:
    crit = b["critical_spin_linear_rad_s"]
    about = "its axis" if b["kind"] == "hinge" else "the worst axis"
    return [f"  bound {b['bound']} of frame {b['frame']} ({b['states']} states x "
            f"{b['times']} times):",
            f"    lowest eigenvalue with K_G {b['kg']['min_eigenvalue']:.4g} (rad/s)^2 at "
            f"{b['kg']['state_text']}",
            f"    lowest eigenvalue without  {b['linear']['min_eigenvalue']:.4g} (rad/s)^2 at "
            f"{b['linear']['state_text']}",
            "    without K_G definiteness is lost above "
            + (f"{crit:.4g} rad/s about {about}" if crit else "no spin rate of the frame")]


def format_report(report: dict) -> str:
    lines = [f"check {report['scene']} over 0..{report['t_end']:.4g} s"]
    lines += [_motion_line(f, m) for f, m in report.get("motion", {}).items()]
    for name, e in report["panels"].items():
        crit = e["critical_spin_linear_rad_s"]
        lines += [
            f"panel {name}: {e['n_modes']} modes, f = {e['frequencies_hz'][0]:.4g}..{e['frequencies_hz'][-1]:.4g} Hz",
            f"  lowest stiffness eigenvalue with K_G   {e['min_eigenvalue_kg']:.4g} (rad/s)^2 at t = {e['time_of_min_kg']:.4g} s",
            f"  lowest stiffness eigenvalue without    {e['min_eigenvalue_linear']:.4g} (rad/s)^2 at t = {e['time_of_min_linear']:.4g} s",
            f"  peak spin {e['max_spin_rad_s']:.4g} rad/s; without K_G definiteness is lost above "
            + (f"{crit:.4g} rad/s" if crit else "no spin rate"),
            f"  step resolving the retained modes      {e['dt_resolving_modes']:.3g} s",
            f"  element aspect ratio                   {e['element_aspect_ratio']:.3g} "
            f"({e['mesh']})",
            f"  smallest scaled Jacobian               "
            f"{e['element_quality']['min_scaled_jacobian']:.2g} "
            f"({e['element_quality']['cells']} cells, from the "
            f"{e['element_quality']['measured']})",
            "  mesh error (frequencies at rest and spun, 1 refinement) " + _error_text(e),
            f"  residuals: modal {e['modal_residual_max']:.2g}, static "
            + (", ".join(f"{k} {v:.2g}" for k, v in e["static_residuals"].items()) or "-"),
            "  nl basis                               " + _nl_line(e["nl"]),
        ] + (_bound_lines(e["bound"]) if "bound" in e else [])
    for w in report["warnings"]:
        lines.append(f"warning: {w}")
    if not report["warnings"]:
        lines.append("no warnings")
    return "\n".join(lines)
