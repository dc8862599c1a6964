"""A model added in one module: a rigid panel (no deformation at all) registered in a
fixture through the model protocol alone (``models.register``), and removed after. run,
compare, check and render take it, its own option appears in ``run --help``, and its
clamp loads are the rigid-body loads: the drive torque of a rigid strip spun about its
root is I alpha with I = m (L^2 / 3 + w^2 / 12), computed here from the drawn sizes."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from conftest import beam_scene, write_scene
from flexdyn.models import driver
from flexdyn import models
from flexdyn.models.driver import RunOptions
from flexdyn.input.scene import load_scene

L, W, T, RHO = 1.0, 0.05, 0.01, 7800.0
OMEGA, T_SPIN = 6.0, 1.0


# --- the toy model: one module's worth of code ------------------------------------------------

def toy_offline(scene, opts, setup):
    """The panel's lowest mode as the field basis (its coordinate stays zero) and the
    rigid-body load operators of the reduced model."""
    from flexdyn.models.modal_operators import reduced_operators

    reds = {p.name: reduced_operators(p, 1, (), use_cache=opts.use_cache)
            for p in scene.panels.values()}
    return driver.Offline(reds, {p: () for p in reds}, {p: 1 for p in reds})


def toy_online(scene, opts, setup, off):
    from flexdyn.kinematics import loads
    from flexdyn.kinematics.motion import panel_motion

    rows = opts.option("toy_rows") or 101
    t = np.linspace(0.0, setup.t_end, rows)
    runs = {}
    for panel in scene.panels.values():
        m = panel_motion(scene, panel, t)
        zero = np.zeros((rows, 1))
        clamp = loads.clamp_loads(off.panels[panel.name], panel, m.omega, m.scalars(), zero,
                                  zero, zero)
        runs[panel.name] = driver.PanelTrajectory(
            panel.name, np.arange(rows), t, zero, np.zeros((rows, 3 * len(panel.monitors))),
            clamp, True, "", [], float(t[1] - t[0]))
    return runs


def toy_coordinates(scene, opts, out, off, runs, t_stop):
    from flexdyn.models.fields import write_modal

    for name, r in runs.items():
        write_modal(out, off.panels[name], r.t, r.q)
    return []


def toy_summary(scene, opts, setup, off, runs):
    return {"rigid": True}


TOY = models.Model("rigid", "rigid panels (a toy model of the protocol test)",
                   models.Capabilities(campbell=False, adaptive=False),
                   offline=toy_offline, online=toy_online, write_coordinates=toy_coordinates,
                   summary=toy_summary, summary_fields=("rigid",),
                   options=(models.ModelOption("toy_rows", "--toy-rows", int, "N",
                                               "rigid: output rows of the run"),))


# ----------------------------------------------------------------------------------------------

@pytest.fixture
def toy():
    models.register(TOY)
    try:
        yield TOY
    finally:
        del models.REGISTRY[TOY.name]


@pytest.fixture
def scene(tmp_path, cache_env):
    text = beam_scene(length=L, width=W, thickness=T, rho=RHO, nx=8, n_modes=2, t_end=1.0,
                      rate=f"spinup({OMEGA}, {T_SPIN})")
    return load_scene(write_scene(tmp_path, text))


def test_toy_model_runs_and_its_loads_are_the_rigid_body_loads(toy, scene, tmp_path):
    res = models.run(scene, RunOptions(model="rigid", out=tmp_path / "rigid", quiet=True,
                                       plots=False, model_options={"toy_rows": 51}))
    assert res.status == 0
    summary = json.loads((tmp_path / "rigid" / "summary.json").read_text())
    assert set(driver.SUMMARY_KEYS) | {"rigid"} <= set(summary)
    assert summary["model"] == "rigid" and len(res.history) == 51
    t = res.history[:, 0]
    alpha = np.where(t < T_SPIN, OMEGA / T_SPIN * (1 - np.cos(2 * np.pi * t / T_SPIN)), 0.0)
    inertia = RHO * L * W * T * (L ** 2 / 3 + W ** 2 / 12)
    torque = res.history[:, 1 + res.columns.index("hub.torque")]
    np.testing.assert_allclose(torque, inertia * alpha, rtol=1e-6, atol=1e-9 * inertia * OMEGA)
    tip = res.history[:, 1 + res.columns.index("beam.tip.u2")]
    assert np.all(tip == 0.0)


def test_cli_check_and_render_take_the_toy_model(toy, scene, tmp_path):
    from flexdyn import cli
    from flexdyn.reports.check import check_scene

    text = io.StringIO()
    with contextlib.redirect_stdout(text), pytest.raises(SystemExit):
        cli.main(["run", "--help"])
    assert "--toy-rows" in text.getvalue() and "rigid:" in text.getvalue()
    out = tmp_path / "rigid"
    assert cli.main(["--quiet", "run", str(scene.path), "--model", "rigid", "--toy-rows", "21",
                     "--no-plots", "--out", str(out)]) == 0
    assert len(json.loads((out / "summary.json").read_text())["panels"]) == 1
    assert check_scene(scene)["panels"]["beam"]
    pytest.importorskip("pyvista")
    from flexdyn.reports.render import render

    picture = render(out, tmp_path / "rigid.png", size=(160, 120))
    assert picture.exists()


def test_compare_takes_the_toy_model(toy, scene, tmp_path):
    """Against the full model a rigid panel misses the whole deflection: its tip error is
    total (100 %), its drive torque close (the strip is stiff)."""
    from flexdyn.reports.compare import compare

    report = compare(scene, ["rigid"], [1], tmp_path / "cmp", dt=0.01, quiet=True)
    entry = next(e for e in report["entries"] if e["model"] == "rigid")
    errors = entry["errors"]
    assert errors["beam.tip.u2"]["rel_l2"] == pytest.approx(1.0)       # no deflection at all
    assert errors["beam.clamp.F1"]["rel_l2"] < 1e-2                    # the rigid-body loads
    assert (tmp_path / "cmp" / "report.md").read_text().count("rigid") >= 1
