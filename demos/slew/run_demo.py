# %% [markdown]
# # A spacecraft with two flexible wings, slewed rest to rest
#
# A small spacecraft's bus (400 kg, I_zz = 150 kg m^2) carries two wings, the paper's
# plates (2.0 m x 1.2 m x 2 mm aluminium), clamped along their 1.2 m edge to the bus sides
# at x = +-0.6 m, that edge along the slew axis z; wing 2 is wing 1 turned by 180 degrees
# about z. The bus is a torque-driven hinge on ground (FORMULATION.md section 10): its angle
# theta follows from the applied torque, and the wings answer back through their clamp
# loads (section 7). Two manoeuvres of 0.5 rad from rest:
#
# * ``bangbang.toml``, open loop: +T for t < 15 s, -T until t_s = 30 s, then nothing, with
#   T = 0.5041 N m chosen so that a rigid spacecraft turns by 0.5 rad; coast to 60 s;
# * ``pd.toml``, closed loop: tau = -40 (theta - ramp(0.5, 20)) - 190 theta_dot, a PD law
#   of bandwidth 0.42 rad/s (damping ratio 1) on a target ramped over 20 s, to 60 s.
#
# Against each, the rigid-wing answer: the same torque law on I_total = I_bus + the wings'
# rigid inertia about z from the box dimensions (226.83 kg m^2): for the bang-bang torque
# theta_rigid(t) in closed form, for the PD law the rigid ODE I_total theta'' = tau(t,
# theta, theta') integrated by scipy. What the flexible wings change is theta -
# theta_rigid: the wings lag, so the bus runs ahead of the rigid spacecraft while the torque
# accelerates it and behind while it brakes, and rings with them afterwards.
#
# Models: ``kg`` (the paper's, with the motion-induced stiffness K_G), ``nl`` (the nonlinear
# reduced model, FORMULATION.md section 5) and ``full`` (the nonlinear finite-element
# model, the reference), all on the scenes' mesh (8 x 4 quadratic hexahedra per wing) at
# the same fixed 40 ms steps, so the differences between them are the models' own.
#
# Run: ``python demos/slew/run_demo.py`` (about 4.5 minutes on 2 cores, ``full`` most of
# it); ``--coarse`` is a quick version (4 x 2 elements, 6 modes, 16 s; the tests run it).
# ``README.md`` beside this file has the results. It prints, per scene, the
# models' runs, a table (peak theta - theta_rigid, hub rate error, peak tip deflection,
# residual vibration, final attitude error, angular-momentum drift, wall time and speed-up
# against ``full``), each model's difference from ``full``, and what they mean; it writes,
# under ``--out``: ``fig_bangbang.png``, ``fig_pd.png`` (hub angle and rate, theta -
# theta_rigid, tip deflection, every model), ``table.md``, and per scene ``report.md`` /
# ``report.json`` / ``error_vs_runtime.png`` (``flexdyn.reports.compare``) and one run
# directory per model; ``make_pictures.py`` redraws the figures from them.

# %%
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from flexdyn import models  # noqa: E402
from flexdyn.errors import FlexdynError  # noqa: E402
from flexdyn.input.scene import load_scene, write_scene  # noqa: E402
from flexdyn.models.driver import RunOptions  # noqa: E402
from flexdyn.output import read_history  # noqa: E402
from flexdyn.reports.compare import report_models  # noqa: E402

SCENES = {"bangbang": "bangbang.toml", "pd": "pd.toml"}
MODELS = ("kg", "nl", "full")
FRAME, WINGS, MONITOR, DEFLECTION = "bus", ("wing1", "wing2"), "tip", "u3"
TARGET = 0.5            # rad: both manoeuvres' final attitude
BANGBANG = {"T": 0.5041, "t_s": 30.0}   # bangbang.toml's torque law (checked against it)
# the manoeuvre's end: the bang-bang torque's; the PD loop's attitude within 1.3e-4 rad of
# the target (rigid), 20 s after its ramp
AFTER = {"bangbang": 30.0, "pd": 40.0}
TITLES = {"bangbang": "bang-bang slew, 0.5 rad in 30 s, then coast",
          "pd": "PD slew to a target ramped to 0.5 rad in 20 s"}
COARSE = {f"panels.{w}.{k}": v for w in WINGS
          for k, v in (("mesh.nx", 4), ("mesh.ny", 2), ("n_modes", 6))}
COARSE_T_END = 16.0


def scene_path(name: str, directory: Path, coarse: bool) -> Path:
    """The scene ``name``; coarse: 4 x 2 elements, 6 modes, written beside the runs."""
    path = HERE / SCENES[name]
    if not coarse:
        return path
    directory.mkdir(parents=True, exist_ok=True)
    return write_scene(path, COARSE, directory / f"coarse_{path.name}")


# %% [markdown]
# ## The rigid spacecraft
#
# I_total about the hinge axis n: the bus's n.J.n plus, per wing, the box's inertia about
# the frame origin, J_c + m (|c|^2 1 - c c^T) with centre c = origin + R (L/2, 0, 0) and J_c
# the box's central inertia m/12 diag(w^2 + h^2, L^2 + h^2, L^2 + w^2) in the panel's axes
# turned by R. Bang-bang (+T to t_s/2, -T to t_s, alpha = T / I_total): theta = alpha t^2/2,
# then theta_f - alpha (t_s - t)^2 / 2, then theta_f = alpha t_s^2 / 4.

# %%
def rigid_inertia(scene, frame: str) -> float:
    """I_total about the hinge axis of ``frame``: its rigid body's and its boxes' (rigid)."""
    f = scene.frames[frame]
    n = f.hinge.axis / np.linalg.norm(f.hinge.axis)
    c = np.asarray(f.center, float)
    total = n @ f.inertia @ n + f.mass * (c @ c - (n @ c) ** 2)
    for p in scene.panels.values():
        if p.frame != frame:
            continue
        m = p.material.rho * p.length * p.width * p.thickness
        L, w, h = p.length, p.width, p.thickness
        R = np.asarray(p.rotation, float)
        J = R @ np.diag([w * w + h * h, L * L + h * h, L * L + w * w]) @ R.T * m / 12
        c = np.asarray(p.origin, float) + R @ np.array([L / 2, 0.0, 0.0])
        J += m * (c @ c * np.eye(3) - np.outer(c, c))
        total += n @ J @ n
    return float(total)


def bang_bang(t: np.ndarray, T: float, t_s: float, inertia: float) -> tuple:
    """theta_rigid, theta_dot_rigid of the bang-bang slew (closed form)."""
    a, half = T / inertia, t_s / 2
    theta_f = a * half ** 2
    theta = np.where(t < half, a * t ** 2 / 2,
                     np.where(t < t_s, theta_f - a * (t_s - t) ** 2 / 2, theta_f))
    rate = np.where(t < half, a * t, np.where(t < t_s, a * (t_s - t), 0.0))
    return theta, rate


def check_bang_bang(torque) -> None:
    """The scene's torque law is BANGBANG's (sampled away from its switches)."""
    T, t_s = BANGBANG["T"], BANGBANG["t_s"]
    t = np.linspace(0.0, 2 * t_s, 601)
    t = t[np.abs(np.mod(t, t_s / 2)) > 1e-6]
    law = np.where(t < t_s / 2, T, np.where(t < t_s, -T, 0.0))
    scene_law = torque.partials(t, 0.0, 0.0)[0]
    if not np.allclose(scene_law, law, rtol=0, atol=1e-12):
        raise SystemExit(f"bangbang.toml's torque {torque.text!r} is not BANGBANG {BANGBANG}")


def rigid_ode(torque, inertia: float, t: np.ndarray) -> tuple:
    """theta_rigid, theta_dot_rigid of I theta'' = tau(t, theta, theta') from rest
    (scipy, tight tolerances, steps shorter than the rows)."""
    def rhs(s, y):
        return [y[1], float(torque.partials(s, y[0], y[1])[0]) / inertia]

    sol = solve_ivp(rhs, (0.0, float(t[-1])), [0.0, 0.0], t_eval=t, rtol=1e-10, atol=1e-13,
                    max_step=float(t[1] - t[0]) if len(t) > 1 else np.inf)
    return sol.y[0], sol.y[1]


def rigid_solution(name: str, scene, t: np.ndarray) -> tuple:
    """The rigid-wing theta and theta_dot of scene ``name`` on the times t."""
    torque, inertia = scene.frames[FRAME].hinge.torque, rigid_inertia(scene, FRAME)
    if name == "bangbang":
        check_bang_bang(torque)
        return bang_bang(t, BANGBANG["T"], BANGBANG["t_s"], inertia)
    return rigid_ode(torque, inertia, t)


# %% [markdown]
# ## One model's numbers
#
# From a run's history (the hub's FRAME.theta, theta_dot, the wing tips' out-of-plane
# deflection u3, system.H3) and the rigid solution on its rows: the peaks of theta -
# theta_rigid and theta_dot - theta_dot_rigid; the peak tip deflection; the residual
# vibration, the largest tip deflection after the manoeuvre (``AFTER``); the final attitude
# error, the mean of theta - 0.5 rad over the last ``FINAL_WINDOW`` s (five coupled
# periods), and the hub's jitter about that mean there; the angular momentum: summary.json's
# drift (its change over the rows from the last torque on, relative to H there) and the
# change over the rows from ``SETTLE`` s later on, relative to the run's peak |H| (a
# rest-to-rest manoeuvre ends at H ~ 0, where the first is ill-conditioned).

# %%
FINAL_WINDOW = 10.0     # s
SETTLE = 1.0            # s: after the last torque, the integrator's switch transient gone


def column(columns: list, data: np.ndarray, name: str) -> np.ndarray:
    return data[:, 1 + columns.index(name)]


def hub_numbers(t: np.ndarray, theta: np.ndarray, rate: np.ndarray, rigid: tuple,
                after: float) -> dict:
    """The hub's quantities: theta, its rate, their differences from the rigid answer, the
    final attitude error and jitter (None on a run that ends before the window)."""
    out = {"t": t, "theta": theta, "rate": rate, "error": theta - rigid[0],
           "rate_error": rate - rigid[1], "final_error": None, "jitter": None}
    final = t >= t[-1] - FINAL_WINDOW
    if t[-1] - FINAL_WINDOW >= after:
        mean = float(theta[final].mean())
        out.update(final_error=mean - TARGET, jitter=float(np.abs(theta[final] - mean).max()))
    return out


def momentum_numbers(columns: list, data: np.ndarray, summary: dict) -> dict:
    """summary.json's angular-momentum drift, and the change of system.H3 from SETTLE s
    after the last torque on and its final value, relative to its peak."""
    out = {"H": None, "H_settled": None, "H_final": None, "H_end": None}
    H = summary.get("angular_momentum")
    if not H or "system.H3" not in columns:
        return out
    t, H3 = data[:, 0], column(columns, data, "system.H3")
    peak = np.abs(H3).max()
    settled = t >= t[H["from_row"]] + SETTLE
    out.update(H=H["max_relative_change"], H_final=float(H3[-1] / peak), H_end=float(H3[-1]))
    if settled.sum() > 1:
        out["H_settled"] = float(np.abs(H3[settled] - H3[settled][0]).max() / peak)
    return out


def numbers(columns: list, data: np.ndarray, summary: dict, rigid: tuple,
            after: float) -> dict:
    """The table's quantities of one run (the text above)."""
    t = data[:, 0]
    theta, rate = (column(columns, data, f"{FRAME}.{k}") for k in ("theta", "theta_dot"))
    tips = [column(columns, data, f"{w}.{MONITOR}.{DEFLECTION}") for w in WINGS]
    late = t >= after
    out = hub_numbers(t, theta, rate, rigid, after)
    out.update(momentum_numbers(columns, data, summary))
    out.update(tip=tips[0], wing_asymmetry=float(np.abs(tips[0] - tips[1]).max()),
               residual=float(np.abs(tips[0][late]).max()) if late.any() else None,
               online=summary["wall_time_s"]["online"],
               offline=summary["wall_time_s"]["offline"],
               dt=summary["dt"], rho_inf=summary["rho_inf"])
    return out


def rigid_numbers(t: np.ndarray, rigid: tuple, after: float) -> dict:
    """The rigid spacecraft's row: no flexibility, its final attitude error."""
    out = hub_numbers(t, rigid[0], rigid[1], rigid, after)
    out.update(tip=np.zeros_like(t), residual=None, online=None, offline=None, H=None,
               H_settled=None, H_final=None, H_end=None)
    return out


def differences(x: dict, ref: dict) -> dict:
    """Largest difference of theta - theta_rigid, theta_dot and the tip deflection from
    the reference's, relative to the reference's peak of each (same rows)."""
    return {k: float(np.abs(x[k] - ref[k]).max() / np.abs(ref[k]).max())
            for k in ("error", "rate", "tip")}


# %% [markdown]
# ## The table

# %%
def fmt(x, scale: float = 1.0, spec: str = ".4g") -> str:
    return "-" if x is None else format(x * scale, spec)


def table(rows: dict) -> str:
    """Markdown: one row per model (``rows``: label -> numbers), milli-units."""
    head = ["model", "peak abs(theta - theta_rigid) (mrad)",
            "peak abs(theta_dot - theta_dot_rigid) (mrad/s)", "peak tip u3 (mm)",
            "residual tip u3 after the manoeuvre (mm)", "final attitude error (mrad)",
            "hub jitter at the end (mrad)", "H drift (summary)",
            f"H drift from {SETTLE:g} s after the last torque / peak H", "online (s)",
            "speed-up vs full (online)"]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    full = rows.get("full", {}).get("online")
    for label, r in rows.items():
        speed = "-" if r["online"] is None or full is None else f"{full / r['online']:.3g}"
        lines.append("| " + " | ".join([
            label, fmt(np.abs(r["error"]).max(), 1e3), fmt(np.abs(r["rate_error"]).max(), 1e3),
            fmt(np.abs(r["tip"]).max(), 1e3), fmt(r["residual"], 1e3),
            fmt(r["final_error"], 1e3, "+.3g"), fmt(r["jitter"], 1e3, ".3g"),
            fmt(r["H"], spec=".2g"), fmt(r["H_settled"], spec=".1e"),
            fmt(r["online"], spec=".3g"), speed]) + " |")
    return "\n".join(lines) + "\n"


def difference_table(rows: dict) -> str:
    """Markdown: each reduced model's largest difference from full, relative to full's peak."""
    lines = ["| model | theta - theta_rigid | theta_dot | tip u3 |", "|---|---|---|---|"]
    for label, r in rows.items():
        if label in ("full", "rigid"):
            continue
        d = differences(r, rows["full"])
        lines.append(f"| {label} | {d['error']:.2e} | {d['rate']:.2e} | {d['tip']:.2e} |")
    return "\n".join(lines) + "\n"


# %% [markdown]
# ## The pictures: hub angle, rate, theta - theta_rigid and tip deflection, every model

# %%
STYLE = {"rigid": {"color": "0.6", "lw": 2.4}, "full": {"color": "k", "lw": 1.6},
         "kg": {"color": "C0", "ls": "--", "lw": 1.2}, "nl": {"color": "C3", "ls": ":", "lw": 1.4}}


def figure(title: str, rows: dict, after: float, path: Path) -> Path:
    """Four stacked axes against time, every model (and the rigid answer) overlaid."""
    from flexdyn.plots import _pyplot, save_figure

    plt = _pyplot()
    fig, axes = plt.subplots(4, 1, figsize=(7.0, 8.4), sharex=True, dpi=90)
    panels = [("theta", 1.0, "hub angle theta (rad)"),
              ("rate", 1e3, "hub rate theta_dot (mrad/s)"),
              ("error", 1e3, "theta - theta_rigid (mrad)"),
              ("tip", 1e3, f"{WINGS[0]} tip {DEFLECTION} (mm)")]
    for ax, (key, scale, label) in zip(axes, panels):
        for model, r in rows.items():
            if key == "tip" and model == "rigid":
                continue
            ax.plot(r["t"], r[key] * scale, label=model, **STYLE.get(model, {}))
        ax.axvline(after, color="0.5", lw=0.8, ls="-.")
        ax.set_ylabel(label)
    axes[0].legend(loc="lower right", ncol=4)
    axes[0].set_title(title)
    axes[-1].set_xlabel("t (s)")
    return save_figure(fig, path)


# %% [markdown]
# ## The first coupled frequency, the residual vibration and the momentum left
#
# After the bang-bang torque the spacecraft coasts, and the wings ring at the first coupled
# frequency omega_c of wings and bus (above the clamped wing's: the bus turns back against
# them). The torque's switches step the wings' quasi-static deflection delta_s (under alpha
# = T / I_total) by +1, -2, +1: an undamped mode is left with the amplitude
# |1 - 2 e^{i omega_c t_s/2} + e^{i omega_c t_s}| delta_s = 4 sin^2(omega_c t_s / 4) delta_s.
#
# The switches also leave angular momentum: generalized-alpha takes the load at
# t_{n+1-alpha_f} and the inertia at t_{n+1-alpha_m}, so a torque that jumps by dT at a step
# boundary gets (alpha_f - alpha_m) / 2 dT dt too little impulse (alpha_m = (2 rho_inf - 1) /
# (rho_inf + 1), alpha_f = rho_inf / (rho_inf + 1)): here -2T at t_s/2 and +T at t_s leave
# (alpha_f - alpha_m) / 2 T dt, an O(dt) drift of the coasting spacecraft that a smooth
# torque does not have.

# %%
def coupled_frequency(t: np.ndarray, u: np.ndarray) -> float | None:
    """Circular frequency from the zero crossings of u(t) (a straight line through their
    times, half a period apart); None with fewer than four."""
    s = np.signbit(u)
    i = np.nonzero(s[:-1] != s[1:])[0]
    if len(i) < 4:
        return None
    tz = t[i] - u[i] * (t[i + 1] - t[i]) / (u[i + 1] - u[i])
    return float(np.pi / np.polyfit(np.arange(len(tz)), tz, 1)[0])


def coast_frequencies(rows: dict) -> dict:
    """Each model's omega_c from its tip over the coast (from 1 s after t_s; empty if the
    run does not reach it)."""
    out = {}
    for model, r in rows.items():
        coast = r["t"] > BANGBANG["t_s"] + 1.0
        if model != "rigid" and coast.sum() > 10:
            w = coupled_frequency(r["t"][coast], r["tip"][coast])
            if w is not None:
                out[model] = w
    return out


def bang_bang_notes(rows: dict, f1_hz: float, inertia: float) -> list[str]:
    """What the coast says: omega_c, delta_s, the predicted residual against the run's, kg's
    frequency, the momentum the switches leave."""
    full = rows["full"]
    freq = coast_frequencies(rows)
    if "full" not in freq:
        return []
    w, t, u = freq["full"], full["t"], full["tip"]
    accelerating = (t > 2.0) & (t < BANGBANG["t_s"] / 2)
    delta = float(u[accelerating].mean())
    predicted = 4 * np.sin(w * BANGBANG["t_s"] / 4) ** 2 * abs(delta)
    notes = [f"- The wings ring after the slew at the first coupled frequency {w:.5g} rad/s "
             f"(period {2 * np.pi / w:.3g} s; the clamped wing's is {2 * np.pi * f1_hz:.4g} "
             "rad/s: the bus turns back against the wings). The half-slew, 15 s, is "
             f"{w * BANGBANG['t_s'] / 2 / (2 * np.pi):.2f} periods, so the torque's three "
             "switches add nearly in phase: residual amplitude 4 sin^2(omega_c t_s / 4) "
             f"delta_s = {predicted * 1e3:.3g} mm with the quasi-static deflection delta_s = "
             f"{abs(delta) * 1e3:.3g} mm (the mean over the acceleration phase), against "
             f"{full['residual'] * 1e3:.3g} mm in the run. A half-slew of a whole number of "
             "periods would leave almost none."]
    if "kg" in freq:
        notes.append(f"- kg's difference from full grows over the coast: its coupled frequency "
                     f"is {freq['kg']:.5g} rad/s against full's {w:.5g} "
                     f"({freq['kg'] / w - 1:+.1e}; "
                     f"nl {freq.get('nl', float('nan')):.5g}), so its phase slips by "
                     f"{abs(freq['kg'] - w) * (t[-1] - BANGBANG['t_s']):.2g} rad over the coast. "
                     "A tip deflection of twice the plate's thickness stiffens its membrane, "
                     "which a model linear in q does not have (the paper's plate 2 shows the "
                     "same, demos/paper_two_plates).")
    kg = rows.get("kg", {})
    if kg.get("H_final") is not None:
        rho = kg["rho_inf"]
        a_m, a_f = (2 * rho - 1) / (rho + 1), rho / (rho + 1)
        left = (a_f - a_m) / 2 * BANGBANG["T"] * kg["dt"]
        notes.append(f"- Angular momentum: after the slew kg's H3 stays at {kg['H_end']:.3g} N m s "
                     f"(a fraction {kg['H_final']:.1e} of its peak), constant to "
                     f"{kg['H_settled']:.0e} of the peak from {SETTLE:g} s after the last "
                     "switch; a rigid rest-to-rest slew ends at 0. It is what generalized-alpha "
                     f"(rho_inf = {rho:g}) leaves at the switches, (alpha_f - alpha_m) / 2 T dt "
                     f"= {left:.3g} N m s at dt = {kg['dt']:g} s, the same in every model: the "
                     f"spacecraft drifts at {left / inertia:.2g} rad/s, "
                     f"{left / inertia * (t[-1] - BANGBANG['t_s']) * 1e3:.2g} mrad over the "
                     "coast, which is in the final attitude error. summary.json's drift, "
                     f"{kg['H']:.2g} of the peak from two rows after the last switch, is "
                     "generalized-alpha's transient after the torque's jump, which decays by "
                     "about rho_inf per step.")
    return notes


def mesh_check(scene) -> dict:
    """``flexdyn check``'s entry of wing 1: its mesh, frequencies and the change of the
    first three under refinement (the plane's elements doubled)."""
    from flexdyn.reports.check import check_scene

    return check_scene(scene)["panels"][WINGS[0]]


def mesh_note(entry: dict) -> str:
    """Which mesh every model ran on and how far its first frequency is from the refined
    mesh's."""
    err = entry["mesh_error"]
    change = ", ".join(f"{100 * abs(c):.2g} %" for c in err["frequency_change"])
    return (f"Mesh (every model, full included): {entry['mesh']}, {entry['n_modes']} modes per "
            f"wing. Against the {err['refined_text']} mesh (flexdyn check) the first three "
            f"clamped frequencies change by {change}; the first, {entry['frequencies_hz'][0]:.4g}"
            " Hz, carries the response.")


# %% [markdown]
# ## The demo
#
# Every model runs into its own directory under ``--out``/SCENE; the table's rows are read
# back from there (``history.csv`` as written, ``summary.json``), so ``make_pictures.py``
# redraws the figures from a finished run without running anything.

# %%
def scene_rows(name: str, scene, out: Path) -> dict:
    """The rigid answer's and every model's numbers from the run directories under out."""
    columns, data = read_history(out / "full" / "history.csv")
    t = data[:, 0]
    rigid = rigid_solution(name, scene, t)
    rows = {"rigid": rigid_numbers(t, rigid, AFTER[name])}
    for model in MODELS:
        columns, data = read_history(out / model / "history.csv")
        if len(data) != len(t) or not np.allclose(data[:, 0], t):
            raise SystemExit(f"{name}: {model}'s rows are not full's")
        summary = json.loads((out / model / "summary.json").read_text())
        rows[model] = numbers(columns, data, summary, rigid, AFTER[name])
    return rows


def run_scene(name: str, args) -> tuple[dict, str]:
    """Every model on scene ``name``: the rows of the table and the text printed."""
    out = args.out / name
    scene = load_scene(scene_path(name, out, args.coarse))
    t_end = COARSE_T_END if args.coarse else None
    print(f"{name} ({scene.description}):", flush=True)
    check = mesh_check(scene)
    print("  " + mesh_note(check), flush=True)
    results = {}
    for model in MODELS:
        res = results[model] = models.run(scene, RunOptions(model=model, out=out / model,
                                                            t_end=t_end, quiet=True))
        s, w = res.summary, res.summary["wall_time_s"]
        print(f"  {model:>4}: t = 0..{s['t_reached']:.4g} s, "
              f"{'stable' if s['stable'] else 'unstable: ' + s['reason']}, offline "
              f"{w['offline']:.3g} s, online {w['online']:.3g} s", flush=True)
    rows = scene_rows(name, scene, out)
    report_models(scene, results, out, MONITOR, DEFLECTION)
    picture = figure(TITLES[name], rows, AFTER[name],
                     args.out / f"fig_{name}.png")
    text = (f"## {name}: {scene.description}\n\n" + table(rows)
            + "\nLargest difference from full, relative to full's peak:\n\n"
            + difference_table(rows) + "\n" + mesh_note(check) + "\n")
    notes = explain(name, rows, check["frequencies_hz"][0], rigid_inertia(scene, FRAME))
    print("\n" + text + "\n" + "\n".join(notes) + f"\n\n  figure: {picture}\n", flush=True)
    return rows, text + "\n" + "\n".join(notes) + "\n"


def explain(name: str, rows: dict, f1_hz: float, inertia: float) -> list[str]:
    """What the table says (numbers from this run)."""
    full, rigid = rows["full"], rows["rigid"]
    e, de = np.abs(full["error"]).max(), np.abs(full["rate_error"]).max()
    notes = [f"- theta - theta_rigid: the bus runs ahead of the rigid spacecraft while the "
             "torque accelerates it and behind while it brakes: the wings lag (tip u3 > 0 while "
             "the bus accelerates), so less of the torque's angular momentum goes into them "
             f"and more into the bus. Up to {e * 1e3:.3g} mrad and {de * 1e3:.3g} mrad/s "
             f"({100 * de / np.abs(rigid['rate']).max():.2g} % of the rigid peak rate).",
             f"- Both wings deflect alike (largest difference of the two tips, full: "
             f"{full['wing_asymmetry']:.1e} m): the slew drives only the antisymmetric, "
             "bus-coupled mode."]
    if name == "bangbang":
        notes += bang_bang_notes(rows, f1_hz, inertia)
    if name == "pd" and full["residual"] is not None:
        notes.append(f"- The PD loop's bandwidth (0.42 rad/s) is far below the coupled "
                     "frequency: the wings follow it nearly quasi-statically (peak tip "
                     f"{np.abs(full['tip']).max() * 1e3:.3g} mm, at the ramp's corners), and its "
                     "collocated rate feedback damps their ringing: "
                     f"{full['residual'] * 1e3:.2g} mm left from {AFTER[name]:g} s on.")
    if full["final_error"] is not None:
        notes.append(f"- Final attitude error (mean over the last {FINAL_WINDOW:g} s) "
                     f"{full['final_error'] * 1e3:+.3g} mrad, the hub jittering about it by "
                     f"{full['jitter'] * 1e3:.3g} mrad (rigid: {rigid['final_error'] * 1e3:+.3g} "
                     "mrad" + (", from T's rounding to 0.5041 N m)." if name == "bangbang"
                               else ")."))
    for model in ("kg", "nl"):
        d = differences(rows[model], full)
        notes.append(f"- {model} against full: theta - theta_rigid within {100 * d['error']:.2g} "
                     f"%, theta_dot {100 * d['rate']:.2g} %, tip {100 * d['tip']:.2g} % of "
                     f"full's peaks; online {full['online'] / rows[model]['online']:.3g}x "
                     "faster.")
    if name == "pd":
        notes.append("- H drift: '-', the PD torque acts to the end (summary.json has no "
                     "torque-free rows).")
    return notes


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="a spacecraft with two flexible wings, "
                                     "slewed by a bang-bang torque and by a PD law")
    parser.add_argument("--coarse", action="store_true",
                        help=f"4 x 2 elements, 6 modes, {COARSE_T_END:g} s (for tests)")
    parser.add_argument("--scene", choices=sorted(SCENES), action="append",
                        help="default both")
    parser.add_argument("--out", type=Path, default=Path("results") / "slew")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    texts = []
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        for name in args.scene or list(SCENES):
            texts.append(run_scene(name, args)[1])
    except (FlexdynError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return getattr(exc, "exit_status", 2)
    (args.out / "table.md").write_text("\n".join(texts))
    print(f"table: {args.out / 'table.md'}; demo wall time {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
