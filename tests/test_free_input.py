"""Input of a free-floating root body: a valid scene's values (initial velocities, the
applied loads' exact time derivatives against analytic ones), and every misuse one line,
exit 2."""

import numpy as np
import pytest

from conftest import beam_scene, run_cli, write_scene
from flexdyn.input.scene import load_scene

BODY = "mass = 10.0\n    inertia = [[1, 0, 0], [0, 1, 0], [0, 0, 2]]"
FREE = ('free = {omega0 = [0, 0, 0.2], velocity0 = [1, 0, -0.5], '
        'torque = ["0.5*sin(t)", 0, "ramp(2, 10)"], force = [0, "3*t**2", 0]}')
TORQUE_DRIVEN = 'hinge = {axis = [1, 0, 0], torque = "-theta"}'


def _frame(name: str, parent: str, keys: str) -> str:
    """A frame table ``name`` under ``parent`` with ``keys``."""
    return f'[frames.{name}]\n    parent = "{parent}"\n    {keys}'


def _scene(frame: str, frames: str = "") -> str:
    """The beam scene with hub keys ``frame`` and further frame tables ``frames``."""
    return beam_scene(nx=4, frame=frame, panel_extra=frames)


def test_free_body_scene_loads(tmp_path):
    arm = _frame("arm", "hub", 'hinge = {axis = [0, 1, 0], rate = "0.1"}')
    scene = load_scene(write_scene(tmp_path, _scene(f"{FREE}\n    {BODY}", arm)))
    hub, free = scene.frames["hub"], scene.frames["hub"].free
    assert hub.is_free and hub.is_dynamic
    assert hub.hinge is None and hub.omega is None and hub.velocity is None
    assert not scene.frames["arm"].is_free and not scene.frames["arm"].is_dynamic
    assert scene.dynamic_frames == ("hub",)
    np.testing.assert_array_equal(free.omega0, [0.0, 0.0, 0.2])
    np.testing.assert_array_equal(free.velocity0, [1.0, 0.0, -0.5])
    t = np.array([0.0, 2.0, 10.0, 15.0])
    ramp = t < 10
    expected_torque = [
        (0.5 * np.sin(t), 0.5 * np.cos(t), -0.5 * np.sin(t)),
        (0 * t, 0 * t, 0 * t),
        (np.where(ramp, 0.2 * t, 2.0), np.where(ramp, 0.2, 0.0), 0 * t),
    ]
    for component, expected in zip(free.torque, expected_torque):
        for got, want in zip(component.derivatives(t), expected):
            np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-15)
    f, df, d2f = free.force[1].derivatives(t)
    np.testing.assert_allclose(np.stack([f, df, d2f]), [3 * t**2, 6 * t, 6 + 0 * t],
                               rtol=1e-14)


def test_free_body_defaults_to_rest_without_loads(tmp_path):
    scene = load_scene(write_scene(tmp_path, _scene(f"free = {{}}\n    {BODY}")))
    free = scene.frames["hub"].free
    np.testing.assert_array_equal(np.stack([free.omega0, free.velocity0]), np.zeros((2, 3)))
    for load in free.torque + free.force:
        assert load.is_constant() and [float(x) for x in load.derivatives(3.0)] == [0, 0, 0]


def test_frames_without_free_are_not_free(tmp_path):
    scene = load_scene(write_scene(tmp_path, beam_scene(nx=4, rate="spinup(4, 15)")))
    assert scene.frames["hub"].free is None and not scene.frames["hub"].is_free
    assert scene.dynamic_frames == ()


BAD = {
    "free with a parent": (f'parent = "base"\n    {FREE}\n    {BODY}',
                           _frame("base", "ground", "origin = [0, 0, 1]"), "frames.hub.free",
                           "allowed only on root frames (parent = \"ground\")"),
    "free with hinge": (f'{FREE}\n    hinge = {{axis = [0, 0, 1], rate = 1}}\n    {BODY}', "",
                        "frames.hub.free", "'free' cannot be combined with 'hinge'"),
    "free with omega": (f'{FREE}\n    omega = [0, 0, 1]\n    {BODY}', "", "frames.hub.free",
                        "'free' cannot be combined with 'omega'"),
    "free with velocity": (f'{FREE}\n    velocity = [1, 0, 0]\n    {BODY}', "",
                           "frames.hub.free", "'free' cannot be combined with 'velocity'"),
    "free without mass": (f'{FREE}\n    inertia = [[1, 0, 0], [0, 1, 0], [0, 0, 2]]', "",
                          "frames.hub.mass", "a free body needs mass > 0, got 0"),
    "free with singular inertia": (f'{FREE}\n    mass = 1.0\n    '
                                   'inertia = [[1, 0, 0], [0, 1, 0], [0, 0, 0]]', "",
                                   "frames.hub.inertia",
                                   "a free body needs a positive-definite inertia"),
    "free root with a driven hinge child": (
        f"{FREE}\n    {BODY}", _frame("arm", "hub", f"{TORQUE_DRIVEN}\n    {BODY}"),
        "frames.arm.hinge", "frame 'hub' is a free body and 'arm' has a torque-driven hinge"),
    "theta in a free torque": (f'free = {{torque = [0, "theta", 0]}}\n    {BODY}', "",
                               "frames.hub.free.torque[1]",
                               "'theta' may be used only in a hinge's `torque`"),
    "unknown free key": (f'free = {{omega = [0, 0, 1]}}\n    {BODY}', "",
                         "frames.hub.free.omega", "did you mean 'omega0'?"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_free_body_exits_2_with_one_line(case, tmp_path, cache_env):
    frame, frames, key, fragment = BAD[case]
    path = write_scene(tmp_path, _scene(frame, frames))
    result = run_cli(["check", path], cache_env, cwd=tmp_path)
    assert result.returncode == 2, (result.returncode, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert f"{path}: {key}: " in lines[0] and fragment in lines[0], lines[0]
