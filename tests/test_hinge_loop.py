"""The one-call compiled coupled system of a torque-driven hinge on ground
(``models.hinge_loop``) against the kernels' Python-assembled path (``coupled_hinge``) and
the general frame-tree path (``models.coupled``), on a scene that uses every term of the
ground case (two panels of different sizes, one turned and offset, gravity, an offset
centre of mass, a PD torque of theta and theta_dot, mass damping, an applied force); and
the torque's compiled program against the expression's exact partials."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import write_scene
from flexdyn import models
from flexdyn.input.expr import parse
from flexdyn.input.scene import load_scene
from flexdyn.models import coupled_hinge, expr_kernels, hinge_loop
from flexdyn.models.coupled import CoupledSystem
from flexdyn.models.driver import RunOptions
from flexdyn.timestep.jit import JIT
from test_coupled_hinge import SCENE, random_states, run_history, systems

pytestmark = pytest.mark.skipif(JIT is None, reason="the compiled path needs numba")

# the hub of test_coupled_hinge's scene on ground, its torque a PD law about a ramp
GROUND_SCENE = (SCENE.replace('parent = "arm"\norigin = [0.0, 0.3, 0.05]',
                              'parent = "ground"\norigin = [0.0, 0.3, 0.05]')
                .replace('torque = "0.5*ramp(1, 0.4) - 2*theta - 0.3*theta_dot"',
                         'torque = "-3*(theta - ramp(0.6, 0.5)) - 0.4*theta_dot'
                         ' + 0.05*where(t < 0.3, sin(7*t)**2, abs(theta)**1.5)"'))


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return load_scene(write_scene(tmp_path_factory.mktemp("ground_hinge"), GROUND_SCENE))


EXPRESSIONS = ["-40*(theta - ramp(0.5, 20)) - 190*theta_dot", "3.5", "t",
               "sin(theta)*cos(theta_dot) + tan(0.3*theta)", "exp(-t)*log(2 + theta**2)",
               "sqrt(1 + theta_dot**2) / (1 + abs(theta))", "theta**theta_dot",
               "min(theta, theta_dot, 0.2) - max(t, theta)", "(0 < theta < 1)*theta_dot",
               "where(theta >= theta_dot, theta**3, -theta_dot)", "spinup(4, 15)*theta",
               "(theta != 0.5) + (theta == 0.5)*7 - (t <= 2)*(t > 1)", "-(theta - 2*t)**2"]


@pytest.mark.parametrize("text", EXPRESSIONS)
def test_program_equals_the_expression(text):
    expr = parse(text, "test", state=True)
    code, numbers, _, depth = expr_kernels.programs([expr])
    out, stack = np.empty(3), np.empty((depth, 3))
    for t, th, thd in [(0.3, 0.7, 0.2), (1.5, 0.5, -0.4), (17.0, 1.2, 1.3), (2.0, 0.2, 0.2)]:
        expr_kernels.program_value(code, 0, len(code), numbers, t, th, thd, stack, out)
        want = [float(x) for x in expr.partials(t, th, thd)]
        assert out == pytest.approx(want, rel=1e-13, abs=1e-13), (t, th, thd)


@pytest.mark.parametrize("model", ["kg", "linear", "nl"])
def test_one_call_equals_the_assembled_kernels(scene, model):
    group, sys_ = systems(scene, model)
    assert hinge_loop.ground_case(scene, group, sys_)
    ground = hinge_loop.GroundHinge(scene, group, sys_)
    assembled = coupled_hinge.HingeSystem(scene, group, sys_)
    general = CoupledSystem(scene, group, sys_)
    for t, d, v, a in random_states(ground, 2, (0.0, 0.41, 1.2)):
        r = assembled.residual(t, d, v, a)
        assert np.abs(ground.residual(t, d, v, a) - r).max() <= 1e-13 * np.abs(r).max()
        Ra = assembled.mass_jacobian(t, d, v, a)
        assert np.abs(ground.mass_jacobian(t, d, v, a) - Ra).max() <= 1e-13 * np.abs(Ra).max()
        # the same differences of the same residual: equal to rounding; the panels'
        # columns (the clamp-load gradients, compiled here, numpy there) equal to rounding
        for J, K, G in zip(assembled.jacobians(t, d, v, a), ground.jacobians(t, d, v, a),
                           general.jacobians(t, d, v, a)):
            scale = max(np.abs(J).max(), np.abs(r).max())
            assert np.abs(J - K).max() <= 1e-11 * scale
            assert np.abs(G[:, :ground.x.start] - K[:, :ground.x.start]).max() <= 1e-12 * scale


@pytest.mark.parametrize("model,rtol", [("kg", None), ("nl", None), ("kg", 1e-3),
                                        ("nl", 1e-3)])
def test_run_equals_the_assembled_path(scene, tmp_path, monkeypatch, model, rtol):
    """The compiled run (``GroundHinge.integrate``) against ``timestep.coupled``'s Python
    steps of the kernels (fixed and error-controlled steps): the same algorithm, so the same
    histories to the Newton tolerance's residue."""
    def run(label):
        return run_history(scene, tmp_path / label, model, t_end=0.3 if rtol else 0.6,
                           rtol=rtol)

    columns, ground = run("ground")
    monkeypatch.setattr(hinge_loop, "ground_case", lambda *args: False)
    _, assembled = run("assembled")
    peak = np.abs(assembled).max(axis=0)
    moving = peak > 1e-9 * peak.max()
    diff = np.abs(ground - assembled).max(axis=0)
    # error control: the step sequence follows the Newton residue (~1e-10), amplified, and
    # the clamp loads hold the consistent accelerations, which carry the stiff coordinates'
    # (nl's membrane enrichment) differences times their omega^2
    within = 1e-5 if rtol else 1e-8
    assert (diff[moving] <= within * peak[moving]).all(), \
        [(c, d / p) for c, d, p, m in zip(["t"] + columns, diff, peak, moving)
         if m and d > within * p]
    assert np.ptp(ground[:, 1 + columns.index("hub.theta")]) > 0.03
    if rtol:
        steps = [json.loads((tmp_path / label / "summary.json").read_text())["time_steps"]
                 for label in ("ground", "assembled")]
        for key in ("steps", "rejected_steps", "smallest_step", "largest_step"):
            assert steps[0]["beam"][key] == pytest.approx(steps[1]["beam"][key], rel=1e-5)
        assert steps[0]["beam"]["rejected_steps"] > 0


def test_a_torque_of_theta_that_turns_nan_stops_the_run(tmp_path):
    """sqrt(0.15 - theta) is NaN once the hub (theta0 = 0.1, theta_dot0 = 0.2) passes 0.15
    rad: status 3, the hinge and its angle named, the rows before it kept."""
    text = GROUND_SCENE.replace(
        'torque = "-3*(theta - ramp(0.6, 0.5)) - 0.4*theta_dot + 0.05*where(t < 0.3, '
        'sin(7*t)**2, abs(theta)**1.5)"', 'torque = "sqrt(0.15 - theta)"')
    assert text != GROUND_SCENE
    scene = load_scene(write_scene(tmp_path, text))
    result = models.run(scene, RunOptions(model="kg", out=tmp_path / "out", quiet=True,
                                          plots=False, t_end=0.6))
    reason = result.summary["reason"]
    assert result.status == 3 and "torque of hinge hub is not finite" in reason, reason
    theta = result.history[:, 1 + result.columns.index("hub.theta")]
    assert len(theta) > 5 and np.isfinite(result.history).all() and theta.max() <= 0.15
