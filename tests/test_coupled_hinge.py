"""The compiled coupled step of the reduced models under a torque-driven hinge
(``models.coupled_hinge``: ``linear``, ``kg`` and ``nl``, with its mode-pair inertia) against the general frame-tree path (``models.coupled``): the
same residual and Jacobians at random states of a scene that uses every term (a hinge on a
spinning, accelerating parent under gravity, a torque of theta and theta_dot, an offset
centre of mass, a turned and offset panel with mass-proportional damping and an applied
force), and the same run; where it does not apply, the general path is taken."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import write_scene
from flexdyn import models
from flexdyn.input.scene import load_scene
from flexdyn.kinematics.carrier import carrier_groups
from flexdyn.models import coupled_hinge
from flexdyn.models.coupled import CoupledSystem
from flexdyn.models.driver import RunOptions
from flexdyn.models.modal import active_scalars
from flexdyn.models.modal_operators import reduced_operators
from flexdyn.models.modal_system import ReducedSystem
from flexdyn.models.nl import NonlinearPanel
from flexdyn.models.nl_basis import BasisOptions, nonlinear_operators
from flexdyn.timestep.jit import JIT

pytestmark = pytest.mark.skipif(JIT is None, reason="the compiled path needs numba")

SCENE = """
name = "hinge_kernel"
t_end = 1.5
dt = 0.005
gravity = [0.0, -3.0, -9.81]
[materials.steel]
E = 2.0e11
nu = 0.3
rho = 7800.0
[frames.arm]
parent = "ground"
origin = [0.1, 0.0, 0.0]
hinge = {axis = [1, 0, 0], rate = "0.4*sin(2*t) + 0.1*t"}
[frames.hub]
parent = "arm"
origin = [0.0, 0.3, 0.05]
rotation = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
mass = 4.0
center = [0.02, -0.01, 0.03]
inertia = [[0.05, 0.001, 0], [0.001, 0.06, 0], [0, 0, 0.08]]
hinge = {axis = [0, 0.6, 0.8], torque = "0.5*ramp(1, 0.4) - 2*theta - 0.3*theta_dot", theta0 = 0.1, theta_dot0 = 0.2}
[panels.beam]
frame = "hub"
origin = [0.12, 0.0, 0.0]
rotation = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]
length = 0.8
width = 0.04
thickness = 0.01
material = "steel"
mesh = {nx = 10, ny = 1, layers = 1, order = 2}
monitors = {tip = [0.8, 0.0, 0.0]}
n_modes = 5
damping = {alpha = 0.4}
applied = {push = {at = [0.8, 0, 0], force = [0, "0.3*sin(5*t)", "2*ramp(1, 0.3)"], radius = 0.1}}
[panels.plate]
frame = "hub"
origin = [-0.1, 0.05, 0.0]
rotation = [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]
length = 0.5
width = 0.2
thickness = 0.004
material = "steel"
mesh = {nx = 6, ny = 2, layers = 1, order = 2}
monitors = {tip = [0.5, 0.0, 0.0]}
n_modes = 4
"""


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return load_scene(write_scene(tmp_path_factory.mktemp("hinge"), SCENE))


def systems(scene, model: str) -> tuple:
    """The group's panel systems of ``model`` (linear, kg or nl)."""
    group = carrier_groups(scene)[0]
    out = {}
    for p in group.panels:
        panel = scene.panels[p]
        cases = active_scalars(scene, panel, scene.t_end) if model != "linear" else ()
        if model == "nl":
            basis = nonlinear_operators(panel, panel.n_modes, cases,
                                        BasisOptions(modal_derivatives=4))
            out[p] = NonlinearPanel(basis, scene, panel)
        else:
            red = reduced_operators(panel, panel.n_modes, cases)
            out[p] = ReducedSystem(red, scene, panel, model == "kg")
    return group, out


def random_states(system, seed: int, times: tuple):
    """(t, d, v, a) at each of the times: small random panel coordinates, the hinge at
    theta = 0.7, theta' = -1.3, theta'' = 2.1."""
    rng = np.random.default_rng(seed)
    for t in times:
        d, v, a = (rng.normal(size=system.size) * 1e-3 for _ in range(3))
        d[system.x], v[system.x], a[system.x] = 0.7, -1.3, 2.1
        yield t, d, v, a


@pytest.mark.parametrize("model", ["kg", "linear", "nl"])
def test_compiled_residual_and_jacobians_equal_the_general_path(scene, model):
    group, sys_ = systems(scene, model)
    assert coupled_hinge.compiled_case(scene, group, sys_)
    general = CoupledSystem(scene, group, sys_)
    compiled = coupled_hinge.HingeSystem(scene, group, sys_)
    for t, d, v, a in random_states(general, 1, (0.0, 0.37, 1.2)):
        r = general.residual(t, d, v, a)
        assert np.abs(compiled.residual(t, d, v, a) - r).max() <= 1e-12 * np.abs(r).max()
        # R_a's carrier column is a difference of residuals (affine in a, step 1): exact to
        # the residuals' rounding
        Ra = general.mass_jacobian(t, d, v, a)
        scale = max(np.abs(Ra).max(), np.abs(r).max())
        assert np.abs(compiled.mass_jacobian(t, d, v, a) - Ra).max() <= 1e-12 * scale
        # the panels' columns are exact in both; the carrier's are differences of the
        # residual over 1e-7 of the state: equal to the residuals' rounding over that step
        panels = np.arange(general.x.start)
        for J, K in zip(general.jacobians(t, d, v, a), compiled.jacobians(t, d, v, a)):
            scale = max(np.abs(J).max(), np.abs(r).max())
            assert np.abs(J[:, panels] - K[:, panels]).max() <= 1e-12 * scale
            assert np.abs(J[:, general.x] - K[:, general.x]).max() <= 1e-5 * scale


def run_history(scene, out, model: str, **options) -> tuple:
    """(columns, history) of a run that completes."""
    result = models.run(scene, RunOptions(model=model, out=out, quiet=True, plots=False,
                                          **options))
    assert result.status == 0, result.summary["reason"]
    return result.columns, result.history


def test_compiled_run_equals_the_general_run(scene, tmp_path, monkeypatch):
    def run(label):
        return run_history(scene, tmp_path / label, "kg")

    columns, compiled = run("compiled")
    monkeypatch.setattr(coupled_hinge, "compiled_case", lambda *args: False)
    _, general = run("general")
    peak = np.abs(general).max(axis=0)
    moving = peak > 1e-9 * peak.max()
    diff = np.abs(compiled - general).max(axis=0)
    assert (diff[moving] <= 1e-8 * peak[moving]).all(), \
        [(c, d / p) for c, d, p, m in zip(["t"] + columns, diff, peak, moving) if m]
    theta = compiled[:, 1 + columns.index("hub.theta")]
    assert np.ptp(theta) > 0.05                  # the hinge moved


def test_general_path_where_the_kernel_does_not_apply(scene, tmp_path):
    group, sys_ = systems(scene, "kg")
    text = SCENE.replace('[panels.plate]\nframe = "hub"',
                         '[frames.bracket]\nparent = "hub"\norigin = [0, 0, 0.1]\n'
                         '[panels.plate]\nframe = "bracket"')
    below = load_scene(write_scene(tmp_path, text))
    assert not coupled_hinge.compiled_case(below, carrier_groups(below)[0], sys_)
    assert isinstance(coupled_hinge.hinge_system(scene, group, sys_),
                      coupled_hinge.HingeSystem)



def test_general_path_when_the_kernels_are_not_compiled(scene, monkeypatch):
    """After ``jit.python_fallback`` (the kernels' Python functions in their place) or a
    numba that fails to compile them, the general (numpy) path runs: the kernels' Python
    loops would be slower."""
    group, sys_ = systems(scene, "kg")
    monkeypatch.setattr(coupled_hinge, "_BROKEN", False)
    monkeypatch.setattr(coupled_hinge, "_hinge_rows", coupled_hinge._hinge_rows.py_func)
    assert not coupled_hinge.compiled_case(scene, group, sys_)
    assert type(coupled_hinge.hinge_system(scene, group, sys_)) is CoupledSystem
    monkeypatch.undo()

    class Broken:
        signatures = ()

        def __call__(self, *args):
            raise RuntimeError("numba failed")

    monkeypatch.setattr(coupled_hinge, "_BROKEN", False)
    monkeypatch.setattr(coupled_hinge, "_modal_rows", Broken())
    coupled_hinge.prepare()
    assert coupled_hinge._BROKEN and not coupled_hinge.compiled_case(scene, group, sys_)
