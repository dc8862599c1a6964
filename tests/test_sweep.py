"""Accuracy sweeps (flexdyn.reports.sweep, flexdyn.reports.sweep_plot): the grid, the reference's knobs,
Pareto fronts and cheapest choices against hand-built point sets and a brute-force
dominance check, and end-to-end on the real kg model of a spun-up beam (FE operators),
error-controlled and at fixed steps."""

import math
import time
from pathlib import Path

import numpy as np
import pytest

from flexdyn.errors import InputError
from flexdyn.reports.sweep import (THRESHOLDS, Config, ReferenceSettings, cheapest_under,
                                   configurations, main_error, model_front, parse_values,
                                   pareto_front, reference_dt, reference_rtol, reference_settings,
                                   run_sweep, sweep_report_lines, tighter_than_all)


def entry(model, n, cost, err, rtol=None, stable=True, offline=1.0):
    """An entry in compare.reduced_entry's shape, with one moving monitor."""
    monitors = {"p.tip": {"panel": "p", "status": "ok" if stable else "unstable",
                          "component": "u3", "not_represented": [], "rel_l2": err,
                          "t_reached": 1.0}}
    return {"model": model, "n_modes": n, "rtol": rtol, "dt": None, "stable": stable,
            "reason": "" if stable else "grows", "errors": {},
            "wall_time_s": {"offline": offline, "online": cost}, "monitors": monitors}


def dominated(p, points):
    return any(q[0] <= p[0] and q[1] <= p[1] and (q[0] < p[0] or q[1] < p[1]) for q in points)


# --- Pareto front ---------------------------------------------------------------------------

def test_pareto_front_hand_built_with_ties_and_invalid():
    pts = [(1.0, 0.5, "a"), (1.0, 0.5, "a2"), (1.0, 0.3, "b"), (2.0, 0.3, "c"),
           (3.0, 0.1, "d"), (2.5, None, "unstable"), (4.0, math.nan, "nan"),
           (0.5, 0.9, "e"), (3.0, 0.1, "d2"), (5.0, 0.2, "f")]
    front = pareto_front(pts)
    assert [p[2] for p in front] == ["e", "b", "d"]       # sorted by cost; first of equals
    assert pareto_front([]) == [] and pareto_front([(1.0, None)]) == []


def test_pareto_front_against_brute_force():
    """Random integer points (many ties): the front is exactly the non-dominated points,
    one per distinct (cost, error), in increasing cost and decreasing error."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        pts = [tuple(map(float, p)) for p in rng.integers(0, 8, size=(rng.integers(1, 30), 2))]
        front = pareto_front(pts)
        expected = sorted({p for p in pts if not dominated(p, pts)})
        assert front == expected
        assert all(a[0] < b[0] and a[1] > b[1] for a, b in zip(front, front[1:]))


# --- cheapest under a threshold -------------------------------------------------------------

def test_cheapest_under_hand_built():
    entries = [entry("kg", 4, 0.1, 0.02, 1e-2), entry("kg", 4, 0.3, 0.008, 1e-3),
               entry("kg", 8, 0.3, 0.004, 1e-3),            # same cost, more accurate
               entry("kg", 8, 0.9, 0.0004, 1e-4), entry("kg", 16, 2.0, 0.0002, 1e-5),
               entry("kg", 8, 0.01, None, 1e-2, stable=False),   # cheap but unstable
               entry("linear", 4, 0.1, 0.2), entry("linear", 8, 0.2, 0.05),
               entry("nl", 4, 0.1, 0.001, stable=False)]
    entries[5]["monitors"]["p.tip"].update(status="ok", rel_l2=1e-6)   # a stale number
    under1 = cheapest_under(entries, 1e-2)
    assert under1["kg"].entry is entries[2] and under1["kg"].best is entries[4]
    assert cheapest_under(entries, 1e-3)["kg"].entry is entries[3]
    assert cheapest_under(entries, 1e-4)["kg"].entry is None
    assert under1["linear"].entry is None and under1["linear"].best is entries[7]
    assert under1["nl"].entry is None and under1["nl"].best is None
    # total cost: the offline time counts; ties in both keep the first
    entries[3]["wall_time_s"]["offline"] = 0.1
    assert cheapest_under(entries, 1e-3, cost="total")["kg"].entry is entries[3]
    twins = [entry("kg", 4, 1.0, 0.001), entry("kg", 8, 1.0, 0.001)]
    assert cheapest_under(twins, 1e-2)["kg"].entry is twins[0]
    # the cheapest under any threshold lies on the model's front
    for t in (1e-2, 1e-3):
        assert any(e is cheapest_under(entries, t)["kg"].entry
                   for e in model_front(entries, "kg"))
    with pytest.raises(ValueError, match="cost"):
        cheapest_under(entries, 1e-2, cost="steps")


def test_report_lines_name_the_choices():
    entries = [entry("kg", 4, 0.1, 0.02, 1e-2), entry("kg", 8, 0.3, 0.004, 1e-3),
               entry("kg", 8, 0.9, 0.0004, 1e-4), entry("linear", 4, 0.1, 0.2),
               entry("linear", 8, 0.05, None, stable=False)]
    report = {"scene": "s", "entries": entries,
              "sweep": {"reference": {"rtol": 1e-5, "dt": None}}}
    text = "\n".join(sweep_report_lines(report))
    row = next(line for line in text.splitlines() if line.startswith("| kg |"))
    assert "n=8, rtol=0.001: 0.4 %" in row and "n=8, rtol=0.0001: 0.04 %" in row
    row = next(line for line in text.splitlines() if line.startswith("| linear |"))
    assert row.count("none (best: n=4 at 20 %)") == 2
    assert "rtol = 1e-05, 1/10 of the tightest" in text
    assert "Unstable" in text and "linear n=8" in text
    assert "error < 1 %" in text and "error < 0.1 %" in text
    assert sweep_report_lines({"entries": []}) == []


# --- grid and reference ---------------------------------------------------------------------

def test_configurations_grid():
    grid = configurations(["kg", "linear", "kg"], [4, 8, 4], rtols=[1e-4, 1e-3, 1e-4],
                          dts=[1e-3])
    assert len(grid) == 2 * 2 * 3
    assert [(c.rtol, c.dt) for c in grid[:3]] == [(1e-3, None), (1e-4, None), (None, 1e-3)]
    assert len({c.name for c in grid}) == len(grid) == len({(c.model, c.label) for c in grid})
    assert configurations(["kg"], [4, 8]) == [Config("kg", 4), Config("kg", 8)]
    for bad in (dict(rtols=[0.0]), dict(rtols=[math.inf]), dict(dts=[-1e-3])):
        with pytest.raises(ValueError):
            configurations(["kg"], [4], **bad)
    with pytest.raises(ValueError):
        configurations(["kg"], [0])


def test_reference_tighter_than_any_swept():
    rtols, dts = [1e-3, 1e-5, 1e-4], [2e-3, 5e-4]
    assert reference_rtol(rtols) == pytest.approx(1e-6) and reference_dt(dts) == 1.25e-4
    grid = configurations(["kg"], [4], rtols, dts)
    ref = reference_settings(rtols, dts)
    assert tighter_than_all(ref, grid) and (ref.rtol, ref.dt) == (pytest.approx(1e-6), 1.25e-4)
    assert reference_settings(rtols, scene_dt=1e-3).dt is None     # the scene's output grid
    assert reference_settings() == ReferenceSettings(None, None)
    assert not tighter_than_all(ReferenceSettings(1e-5, None), grid)
    # a reference without error control: fixed steps, a quarter of the finest
    fixed = reference_settings(rtols, dts, adaptive=False)
    assert fixed == ReferenceSettings(None, 1.25e-4) and tighter_than_all(fixed, grid)
    assert reference_settings(rtols, scene_dt=1e-3, adaptive=False).dt == 2.5e-4
    with pytest.raises(ValueError, match="step"):
        reference_settings(rtols, adaptive=False)
    with pytest.raises(ValueError, match="tighter"):
        run_sweep(None, lambda c: {}, ReferenceSettings(1e-4, 1e-4), grid)


def test_parse_values():
    assert parse_values("1e-3, 1e-4,1e-3", "--rtol") == [1e-3, 1e-4]
    for bad in ("", "x", "1e-3,0", "-1", "nan", "1e-3,,inf"):
        with pytest.raises(InputError, match="--rtol"):
            parse_values(bad, "--rtol")


def test_plot_pareto_writes_png(tmp_path):
    from flexdyn.reports.sweep_plot import plot_pareto

    entries = [entry("kg", 4, 0.1, 0.02, 1e-2), entry("kg", 8, 0.3, 0.004, 1e-3),
               entry("linear", 4, 0.1, 0.2), entry("linear", 8, 0.05, None, stable=False),
               entry("nl", 4, 0.2, 0.0, 1e-3)]
    report = {"scene": "s", "entries": entries,
              "reference": {"wall_time_s": {"offline": 3.0, "online": 9.0}}}
    path = plot_pareto(report, tmp_path / "sub" / "error_vs_runtime.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 20_000
    assert plot_pareto({"scene": "s", "entries": []}, tmp_path / "empty.png").exists()


# --- end to end: the real kg model ----------------------------------------------------------

SPINUP = dict(nx=12, n_modes=6, t_end=3.0, rate="spinup(30, 1.5)")   # in-plane u2 at the tip


def _stacked(red, scene, panel):
    """kg's ReducedSystem as a StackedSystem (error control needs the stacks)."""
    from flexdyn.models.modal_system import ReducedSystem

    system = ReducedSystem(red, scene, panel, with_kg=True)
    if hasattr(system, "stacks"):
        return system
    from test_adaptive import stacked_reduced
    return stacked_reduced(red, scene, panel)


def _run_result(scene, red, panel, tr, wall, out):
    """A RunResult of an integrated panel (its tip history), as the modal model makes it."""
    from flexdyn.output import monitor_columns
    from flexdyn.models.modal_system import monitor_matrix
    from flexdyn.models.driver import RunResult

    summary = {"model": "kg", "n_modes": {panel.name: red.n}, "stable": tr.completed,
               "reason": tr.reason, "wall_time_s": {"offline": 0.0, "online": wall},
               "panels": {panel.name: {"stable": tr.completed, "reason": tr.reason,
                                       "t_reached": float(tr.t[-1])}},
               "steps": tr.accepted, "rejected": tr.rejected}
    history = np.column_stack([tr.t, tr.d @ monitor_matrix(red.monitor_modes, panel, red.n).T])
    return RunResult(summary, Path(out), 0, monitor_columns(scene.panels.values()), history)


def _spinup_operators(tmp_path, counts):
    """The spun-up beam's scene, its panel and kg's FE operators at each mode count."""
    from conftest import beam_scene, write_scene
    from flexdyn.kinematics.motion import active_scalars
    from flexdyn.models.modal_operators import reduced_operators
    from flexdyn.input.scene import load_scene

    scene = load_scene(write_scene(tmp_path, beam_scene(**SPINUP)))
    panel = scene.panels["beam"]
    cases = active_scalars(scene, panel, scene.t_end)
    return scene, panel, {n: reduced_operators(panel, n, cases) for n in counts}


def test_rtol_sweep_real_kg(tmp_path):
    """kg on FE operators of a spun-up beam, n = 2 and 6, rtol 1e-2..1e-5, against n = 6
    at the reference tolerance (rtol / 10): at n = 6 the error falls with rtol, about in
    proportion; n = 2 stalls at its truncation error. Cost = steps taken (deterministic):
    the front, and the cheapest configuration under 1 % and 0.1 %, are those a brute-force
    search over the directly computed tip errors finds; under 0.1 % it needs n = 6."""
    from flexdyn.reports.compare import reduced_entry
    from flexdyn.reports.scores import main_component_error
    from flexdyn.timestep.integrate import integrate

    scene, panel, reds = _spinup_operators(tmp_path, (2, 6))
    rtols = [1e-2, 1e-3, 1e-4, 1e-5]
    grid = configurations(["kg"], [2, 6], rtols)
    reference = reference_settings(rtols)

    def solve(n, rtol):
        t0 = time.perf_counter()
        tr = integrate(_stacked(reds[n], scene, panel), scene.t_end, 1e-3, rtol=rtol)
        return tr, time.perf_counter() - t0

    tr_ref, w_ref = solve(6, reference.rtol)
    ref = _run_result(scene, reds[6], panel, tr_ref, w_ref, tmp_path / "ref")
    u_ref = ref.history[:, 2]                                # tip u2
    direct = {}

    def run_config(c):
        tr, wall = solve(c.n, c.rtol)
        res = _run_result(scene, reds[c.n], panel, tr, wall, tmp_path / c.name)
        assert np.allclose(tr.t, ref.history[:, 0])          # the same output grid
        err = np.linalg.norm(res.history[:, 2] - u_ref) / np.linalg.norm(u_ref)
        direct[c.name] = (tr.accepted + tr.rejected, err, c)
        return dict(reduced_entry(scene, res, ref, c.n), steps=tr.accepted + tr.rejected)

    result = run_sweep(scene, run_config, reference, grid)
    entries = result["entries"]
    for e, c in zip(entries, grid):
        steps, err, _ = direct[c.name]
        assert main_error(e) == main_component_error(e)
        assert main_error(e) == pytest.approx(err, rel=0.05)     # u2, trapezoid vs sum
    err6 = [direct[Config("kg", 6, r).name][1] for r in rtols]
    assert all(a > b for a, b in zip(err6, err6[1:]))
    assert 0.7 < np.polyfit(np.log(rtols[1:]), np.log(err6[1:]), 1)[0] < 1.3
    err2 = [direct[Config("kg", 2, r).name][1] for r in rtols]
    assert err2[-1] > 1e-3 and err2[-1] > 0.8 * err2[1]       # truncation: a floor
    steps = lambda e: e["steps"]                             # noqa: E731
    pts = list(direct.values())
    expected_front = sorted((p for p in pts if not dominated(p, pts)), key=lambda p: p[0])
    assert [e["label"] for e in model_front(entries, "kg", steps)] == \
        [p[2].label for p in expected_front]
    for threshold in THRESHOLDS:
        best = min((p for p in pts if p[1] < threshold), key=lambda p: p[0])
        assert cheapest_under(entries, threshold, steps)["kg"].entry["label"] == best[2].label
    assert cheapest_under(entries, 1e-3, steps)["kg"].entry["n_modes"] == 6
    assert result["sweep"]["reference"]["rtol"] == pytest.approx(1e-6)


def test_dt_sweep_through_the_run_driver(tmp_path):
    """Fixed steps through the real run driver (models.run): kg, n = 4, dt 4e-3..1e-3
    against dt / 4: the error falls as dt^2 (generalized-alpha's order), the report names
    the cheapest step under each threshold, and error_vs_runtime.png is written."""
    from conftest import beam_scene, write_scene
    from flexdyn.reports.compare import make_report, reduced_entry
    from flexdyn import models
    from flexdyn.models.driver import RunOptions
    from flexdyn.input.scene import load_scene
    from flexdyn.reports.sweep_plot import plot_pareto

    scene = load_scene(write_scene(tmp_path, beam_scene(**SPINUP)))
    dts = [4e-3, 2e-3, 1e-3]
    grid = configurations(["kg"], [4], dts=dts)
    reference = reference_settings(dts=dts)
    base = dict(model="kg", n=4, output_dt=4e-3, plots=False, quiet=True)
    ref = models.run(scene, RunOptions(dt=reference.dt, out=tmp_path / "ref", **base))
    result = run_sweep(scene, lambda c: reduced_entry(scene, models.run(
        scene, RunOptions(dt=c.dt, out=tmp_path / c.name, **base)), ref, c.n), reference, grid)
    entries = result["entries"]
    errors = [main_error(e) for e in entries]
    assert 1.7 < np.polyfit(np.log(dts), np.log(errors), 1)[0] < 2.3
    report = make_report(scene, ref, entries)
    report["sweep"] = result["sweep"]
    text = "\n".join(sweep_report_lines(report))
    for threshold in THRESHOLDS:
        choice = cheapest_under(entries, threshold)["kg"]
        under = [e for e, err in zip(entries, errors) if err < threshold]
        assert (choice.entry is None) == (not under)
        if choice.entry is not None:
            assert choice.entry["label"] in text
    assert plot_pareto(report, tmp_path / "error_vs_runtime.png").stat().st_size > 20_000
