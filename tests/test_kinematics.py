"""Frame-tree kinematics against an independent computation: the rotation matrices of
the chain, differentiated numerically in the test."""

import numpy as np

from conftest import write_scene
from flexdyn.kinematics.motion import frame_motion, panel_motion, rotation_about
from flexdyn.input.scene import load_scene

SCENE = """
name = "chain"
t_end = 4.0
[materials.m]
E = 1e9
nu = 0.3
rho = 1000.0
[frames.base]
omega = ["0.3*sin(t)", "0.2", "0.1*t"]
velocity = ["1 + 0.5*t", "0", "cos(t)"]
[frames.arm]
parent = "base"
origin = [1.0, 0.5, -0.2]
rotation = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
hinge = {axis = [1, 1, 0], angle = "0.7*sin(1.3*t) + 0.2*t"}
[frames.wrist]
parent = "arm"
origin = [0.3, 0.0, 0.4]
hinge = {axis = [0, 0, 1], rate = "spinup(3, 2)"}
[panels.p]
frame = "wrist"
origin = [0.1, 0.2, 0.0]
rotation = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
length = 1.0
width = 0.2
thickness = 0.01
material = "m"
"""


def _base_pose(t, h=1e-3):
    """Integrate the base's body-component omega and velocity with RK4 (independent)."""
    def skew(w):
        return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    def omega(s):
        return np.array([0.3 * np.sin(s), 0.2, 0.1 * s])
    def vel(s):
        return np.array([1 + 0.5 * s, 0.0, np.cos(s)])
    def f(s, y):
        R = y[:9].reshape(3, 3)
        return np.concatenate([(R @ skew(omega(s))).ravel(), R @ vel(s)])
    y = np.concatenate([np.eye(3).ravel(), np.zeros(3)])
    s, out = 0.0, {}
    grid = np.round(np.arange(0, t.max() + h / 2, h), 12)
    wanted = {round(float(x), 12) for x in t}
    for s_next in grid[1:]:
        k1 = f(s, y); k2 = f(s + h / 2, y + h / 2 * k1)
        k3 = f(s + h / 2, y + h / 2 * k2); k4 = f(s + h, y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        s = s_next
        if round(float(s), 12) in wanted:
            out[round(float(s), 12)] = y.copy()
    return out


def _panel_pose(t, base):
    """Panel orientation and origin in ground, composed from the chain's matrices."""
    n_arm = np.array([1, 1, 0]) / np.sqrt(2)
    C_arm = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float)
    C_pan = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)
    th_arm = 0.7 * np.sin(1.3 * t) + 0.2 * t
    # wrist angle: integral of spinup(3, 2) (closed form)
    T, Om = 2.0, 3.0
    if t < T:
        th_wr = Om / T * (t ** 2 / 2 + (T / (2 * np.pi)) ** 2 * (np.cos(2 * np.pi * t / T) - 1))
    else:
        th_wr = Om / T * (T ** 2 / 2) + Om * (t - T)
    y = base[round(float(t), 12)]
    R0, x0 = y[:9].reshape(3, 3), y[9:]
    R1 = R0 @ C_arm @ rotation_about(n_arm, np.array([th_arm]))[0]
    x1 = x0 + R0 @ np.array([1.0, 0.5, -0.2])
    R2 = R1 @ rotation_about(np.array([0, 0, 1.0]), np.array([th_wr]))[0]
    x2 = x1 + R1 @ np.array([0.3, 0.0, 0.4])
    return R2 @ C_pan, x2 + R2 @ np.array([0.1, 0.2, 0.0])


def test_chained_hinges_against_differentiated_rotations(tmp_path):
    scene = load_scene(write_scene(tmp_path, SCENE))
    h = 1e-3
    times = np.array([0.5, 1.7, 2.6, 3.3])
    grid = np.concatenate([times + k * h for k in (-2, -1, 0, 1, 2)])
    base = _base_pose(grid, h)
    motion = panel_motion(scene, scene.panels["p"], times)
    for i, t in enumerate(times):
        poses = [_panel_pose(t + k * h, base) for k in (-2, -1, 0, 1, 2)]
        R = [p[0] for p in poses]
        x = [p[1] for p in poses]
        Rdot = (R[0] - 8 * R[1] + 8 * R[3] - R[4]) / (12 * h)
        W = R[2].T @ Rdot                      # skew(omega) in panel components
        omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(motion.omega[i], omega, atol=2e-6)
        acc = (x[1] - 2 * x[2] + x[3]) / h ** 2
        np.testing.assert_allclose(motion.acc_origin[i], R[2].T @ acc, rtol=1e-4, atol=1e-4)


def test_alpha_is_derivative_of_omega(tmp_path):
    scene = load_scene(write_scene(tmp_path, SCENE))
    h = 1e-4
    t = np.array([0.4, 1.9, 2.1, 3.5])
    m = panel_motion(scene, scene.panels["p"], t)
    plus = panel_motion(scene, scene.panels["p"], t + h).omega
    minus = panel_motion(scene, scene.panels["p"], t - h).omega
    np.testing.assert_allclose(m.alpha, (plus - minus) / (2 * h), rtol=1e-6, atol=1e-6)


def test_ground_hinge_closed_form(tmp_path):
    text = SCENE.replace('omega = ["0.3*sin(t)", "0.2", "0.1*t"]\nvelocity = ["1 + 0.5*t", "0", "cos(t)"]',
                         'hinge = {axis = [0, 0, 1], rate = "2*t"}')
    scene = load_scene(write_scene(tmp_path, text))
    t = np.linspace(0, 3, 7)
    base = frame_motion(scene, "base", t)
    np.testing.assert_allclose(base.omega, np.outer(2 * t, [0, 0, 1]), atol=1e-14)
    np.testing.assert_allclose(base.alpha, np.outer(np.full_like(t, 2), [0, 0, 1]), atol=1e-14)
    # arm origin at r = (1, 0.5) from the axis: a = -omega^2 r + alpha x r, in base axes
    arm = frame_motion(scene, "arm", t)
    r = np.array([1.0, 0.5, -0.2])
    expected = np.array([np.cross([0, 0, 2], r) + np.cross([0, 0, w], np.cross([0, 0, w], r))
                         for w in 2 * t])
    C = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float)
    n = np.array([1, 1, 0]) / np.sqrt(2)
    th = 0.7 * np.sin(1.3 * t) + 0.2 * t
    R = C @ rotation_about(n, th)
    np.testing.assert_allclose(arm.acc_origin, np.einsum("tji,tj->ti", R, expected), atol=1e-12)
