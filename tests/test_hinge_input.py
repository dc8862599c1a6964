"""Input of a torque-driven hinge: the torque's exact partial derivatives in the hinge
state against analytic ones, a valid scene's values, and every misuse one line, exit 2."""

import numpy as np
import pytest

from conftest import beam_scene, run_cli, write_scene
from flexdyn.errors import InputError
from flexdyn.input.expr import parse
from flexdyn.input.scene import load_scene

PD_LAW = "-400*(theta - ramp(0.5, 20)) - 900*theta_dot"
BODY = "mass = 10.0\n    inertia = [[1, 0, 0], [0, 1, 0], [0, 0, 2]]"
DRIVEN = f'hinge = {{axis = [0, 0, 1], torque = "{PD_LAW}", theta0 = 0.1}}\n    {BODY}'


def _driven(name: str, parent: str) -> str:
    """A frame table ``name`` under ``parent`` about a torque-driven hinge."""
    return (f'[frames.{name}]\n    parent = "{parent}"\n    '
            f'hinge = {{axis = [1, 0, 0], torque = "-theta"}}\n    {BODY}')


def _scene(frame: str, frames: str = "") -> str:
    """The beam scene with hub keys ``frame`` and further frame tables ``frames``."""
    return beam_scene(nx=4, frame=frame, panel_extra=frames)


# --- partial derivatives ---------------------------------------------------------------


def test_partials_of_a_pd_law_are_its_gains():
    t = np.array([0.0, 5.0, 20.0, 30.0])
    theta, theta_dot = np.array([0.1, -0.2, 0.5, 0.7]), np.array([0.0, 1.0, -2.0, 3.0])
    f, d_theta, d_theta_dot = parse(PD_LAW, "x", state=True).partials(t, theta, theta_dot)
    reference = 0.5 * np.minimum(t / 20, 1.0)
    np.testing.assert_allclose(f, -400 * (theta - reference) - 900 * theta_dot, rtol=1e-14)
    np.testing.assert_array_equal(d_theta, np.full(4, -400.0))
    np.testing.assert_array_equal(d_theta_dot, np.full(4, -900.0))


def test_partials_of_nonlinear_torques_match_analytic_ones():
    t = np.linspace(0.0, 2.0, 5)
    theta, theta_dot = np.array([[-1.0], [0.3], [2.0]]), 1.5
    f, d_theta, d_theta_dot = parse("sin(theta)*theta_dot**2 + t", "x",
                                    state=True).partials(t, theta, theta_dot)
    assert f.shape == d_theta.shape == d_theta_dot.shape == (3, 5)
    np.testing.assert_allclose(f, np.sin(theta) * theta_dot**2 + t, rtol=1e-14)
    np.testing.assert_allclose(d_theta, np.cos(theta) * theta_dot**2 + 0 * t, rtol=1e-14)
    np.testing.assert_allclose(d_theta_dot, 2 * np.sin(theta) * theta_dot + 0 * t, rtol=1e-14)
    g, g_theta, g_theta_dot = parse("exp(-theta_dot*t)*theta**3", "x",
                                    state=True).partials(t, theta, theta_dot)
    decay = np.exp(-theta_dot * t)
    np.testing.assert_allclose(g, decay * theta**3, rtol=1e-14)
    np.testing.assert_allclose(g_theta, 3 * theta**2 * decay, rtol=1e-14)
    np.testing.assert_allclose(g_theta_dot, -t * theta**3 * decay, rtol=1e-14)


def test_state_is_never_folded_and_has_no_time_derivatives():
    torque = parse("(2*3)*theta + 0*theta_dot", "x", state=True)
    assert torque.uses_state and not torque.is_constant()
    assert [float(x) for x in torque.partials(1.0, 2.0, 3.0)] == [12.0, 6.0, 0.0]
    with pytest.raises(ValueError):
        torque.derivatives(1.0)
    rate = parse("spinup(4, 15)", "x")
    assert not rate.uses_state and rate.partials(20.0, 1.0, 1.0) == (4.0, 0.0, 0.0)


def test_state_names_outside_torque_are_one_input_error():
    for name in ("theta", "theta_dot"):
        with pytest.raises(InputError) as info:
            parse(f"1 + {name}", "scene.toml: frames.hub.omega[2]")
        assert info.value.where == "scene.toml: frames.hub.omega[2]"
        assert info.value.reason.startswith(f"'{name}' may be used only in a hinge's `torque`")


# --- scenes ----------------------------------------------------------------------------


def test_driven_hinge_scene_loads(tmp_path):
    scene = load_scene(write_scene(tmp_path, _scene(DRIVEN, _driven("boom", "ground"))))
    hub = scene.frames["hub"]
    assert hub.hinge.driven and hub.is_dynamic and hub.hinge.rate is None
    assert hub.hinge.torque.text == PD_LAW and hub.hinge.torque.uses_state
    assert (hub.hinge.theta0, hub.hinge.theta_dot0) == (0.1, 0.0)
    assert scene.dynamic_frames == ("hub", "boom")


def test_prescribed_hinge_is_not_dynamic(tmp_path):
    scene = load_scene(write_scene(tmp_path, beam_scene(nx=4, rate="spinup(4, 15)")))
    assert not scene.frames["hub"].hinge.driven and not scene.frames["hub"].is_dynamic
    assert scene.dynamic_frames == ()


ROOT_BUS = 'omega = [0, 0, 0.1]\n    ' + BODY
BAD = {
    "theta in omega": ('omega = [0, 0, "0.1*theta"]', "", "frames.hub.omega[2]",
                       "'theta' may be used only in a hinge's `torque`"),
    "theta_dot in rate": ('hinge = {axis = [0, 0, 1], rate = "theta_dot"}', "",
                          "frames.hub.hinge.rate", "'theta_dot' may be used only"),
    "torque with rate": ('hinge = {axis = [0, 0, 1], rate = 1, torque = "-theta"}\n    ' + BODY,
                         "", "frames.hub.hinge.torque", "cannot be combined with 'rate'"),
    "torque with angle": ('hinge = {axis = [0, 0, 1], angle = "t", torque = 0}\n    ' + BODY,
                          "", "frames.hub.hinge.torque", "cannot be combined with 'angle'"),
    "none of the three": ("hinge = {axis = [0, 0, 1]}", "", "frames.hub.hinge",
                          "exactly one of 'rate' and 'angle' (a prescribed hinge) or 'torque'"),
    "theta0 without torque": ('hinge = {axis = [0, 0, 1], rate = 1, theta0 = 0.2}', "",
                              "frames.hub.hinge.theta0", "not allowed without 'torque'"),
    "missing mass": ('hinge = {axis = [0, 0, 1], torque = "-theta"}\n    '
                     'inertia = [[1, 0, 0], [0, 1, 0], [0, 0, 2]]', "", "frames.hub.mass",
                     "needs mass > 0, got 0"),
    "singular inertia": ('hinge = {axis = [0, 0, 1], torque = "-theta"}\n    mass = 1.0\n    '
                         'inertia = [[1, 0, 0], [0, 1, 0], [0, 0, 0]]', "",
                         "frames.hub.inertia", "positive-definite inertia"),
    "driven child of driven": (DRIVEN, _driven("arm", "hub"), "frames.arm.hinge",
                               "frames 'hub' and 'arm' both have a torque-driven hinge"),
    "driven siblings": (ROOT_BUS, _driven("a", "hub") + "\n    " + _driven("b", "hub"),
                        "frames.b.hinge", "frames 'a' and 'b' both have a torque-driven hinge"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_driven_hinge_exits_2_with_one_line(case, tmp_path, cache_env):
    frame, frames, key, fragment = BAD[case]
    path = write_scene(tmp_path, _scene(frame, frames))
    result = run_cli(["check", path], cache_env, cwd=tmp_path)
    assert result.returncode == 2, (result.returncode, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert f"{path}: {key}: " in lines[0] and fragment in lines[0], lines[0]
