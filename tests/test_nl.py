"""The nonlinear reduced model ``nl`` (FORMULATION.md section 5) against the full-order
model, the kg model at small amplitude, and its failure reports. Coarse meshes."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from flexdyn.models.driver import RunOptions
from flexdyn.input.scene import load_scene

SECTION = 0.0774597  # the spin-up beam's 3D-stable square section (reference/README.md)


def scene_file(tmp_path: Path, text: str, name: str = "scene.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return load_scene(path)


def beam(tmp_path: Path, *, rate: str, t_end: float, length=10.0, width=SECTION,
         thickness=SECTION, E=4.66667e9, nu=0.0, rho=200.0, nx=10, n_modes=8,
         axis=(0, 0, 1), frame: str | None = None, output_dt=0.05, name="scene.toml"):
    """A cantilever on a hub hinged about ``axis`` at ``rate`` (or on ``frame``)."""
    from conftest import beam_scene

    return scene_file(tmp_path, beam_scene(
        length=length, width=width, thickness=thickness, nx=nx, E=E, nu=nu, rho=rho,
        rate=rate, axis=axis, t_end=t_end, n_modes=n_modes, frame=frame,
        extra=f"output_dt = {output_dt}"), name)


def run(scene, model: str, out: Path, **kw):
    """A run of ``model`` (nl, kg or full) quietly, without plots, through the registry."""
    from flexdyn import models

    return models.run(scene, RunOptions(model=model, out=out, quiet=True, plots=False, **kw))


def component(result, name: str) -> tuple[np.ndarray, np.ndarray]:
    return result.history[:, 0], result.history[:, 1 + result.columns.index(name)]


def rel_l2(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def test_spinup_beam_matches_full_in_deflection_and_shortening(tmp_path):
    """Spin-up to 6 rad/s in 15 s (Simo & Vu-Quoc 1988), the 3D-stable section, through the
    whole spin-up: on the full model's time grid (the same generalized-alpha steps, so only
    the reduction differs) nl follows its transverse tip history and its axial shortening
    (-1.9 cm at the peak deflection), which kg cannot show; nl's own adaptive steps agree too."""
    scene = beam(tmp_path, rate="spinup(6, 15)", t_end=15.0)
    full = run(scene, "full", tmp_path / "full", dt=0.01)
    nl_fixed = run(scene, "nl", tmp_path / "nl", dt=0.01)
    nl_adapt = run(scene, "nl", tmp_path / "nl-adaptive")
    kg = run(scene, "kg", tmp_path / "kg", dt=0.01)
    t, u2_f = component(full, "beam.tip.u2")
    _, u1_f = component(full, "beam.tip.u1")
    assert np.abs(u2_f).max() > 0.5 and u1_f.min() < -0.015       # the benchmark's scale
    for res, tol in ((nl_fixed, 1e-3), (nl_adapt, 5e-3)):     # measured 1e-5 and 7e-4
        assert res.status == 0 and res.summary["stable"]
        t_n, u2 = component(res, "beam.tip.u2")
        _, u1 = component(res, "beam.tip.u1")
        assert np.allclose(t_n, t)
        assert rel_l2(u2, u2_f) < tol, rel_l2(u2, u2_f)
        assert rel_l2(u1, u1_f) < tol, rel_l2(u1, u1_f)
        assert abs(u1.min() - u1_f.min()) < tol * abs(u1_f.min())
    _, u1_kg = component(kg, "beam.tip.u1")
    assert np.abs(u1_kg).max() < 1e-3 * np.abs(u1_f).max()         # kg: no shortening
    basis = nl_fixed.summary["basis"]["beam"]
    assert basis["static_corrections"] == ["static_alpha3", "static_w33"]
    assert basis["size"] == 8 + 2 + len(basis["modal_derivatives"])
    assert nl_adapt.summary["integration"]["beam"]["steps"] < 1500  # fewer than full's


def strip(tmp_path: Path, frame: str, t_end: float, nu=0.3, name="strip.toml", **kw):
    """A 1 m x 50 mm x 10 mm steel strip, bending about its weak axis along x3."""
    return beam(tmp_path, rate="", frame=frame, t_end=t_end, length=1.0, width=0.05,
                thickness=0.01, E=2e11, nu=nu, rho=7800.0, name=name, **kw)


def test_static_large_deflection_matches_full_and_shortens(tmp_path):
    """The strip's frame accelerates transversely, ramped smoothly over 1 s (against a
    first period of 0.12 s) to 340 m/s^2 and held: a quasi-static cantilever under its own
    weight deflecting by 19 % of its length. nl's equilibrium is full's to 0.1 % and shortens
    the tip by 2 cm; kg, linear in q, overshoots the deflection by 4 % and cannot shorten."""
    v3 = "where(t < 1, 340*(t/2 - sin(pi*t)/(2*pi)), 340*(t - 0.5))"
    scene = strip(tmp_path, f'velocity = [0, 0, "{v3}"]', 1.5, output_dt=0.01)
    full, nl, kg = (run(scene, model, tmp_path / model, dt=0.0025) for model in ("full", "nl", "kg"))
    late = full.history[:, 0] >= 1.2
    u3_f, u1_f = (component(full, f"beam.tip.{c}")[1] for c in ("u3", "u1"))
    u3, u1 = (component(nl, f"beam.tip.{c}")[1] for c in ("u3", "u1"))
    u3_kg, u1_kg = (component(kg, f"beam.tip.{c}")[1] for c in ("u3", "u1"))
    assert 0.17 < -u3_f[late].mean() < 0.21 and u1_f[late].mean() < -0.015
    assert abs(u3[late].mean() / u3_f[late].mean() - 1) < 1e-3
    assert abs(u1[late].mean() / u1_f[late].mean() - 1) < 5e-3
    assert rel_l2(u3, u3_f) < 2e-3 and rel_l2(u1, u1_f) < 5e-3
    assert u3_kg[late].mean() / u3_f[late].mean() > 1.02           # no membrane stiffening
    assert np.abs(u1_kg).max() < 1e-6
    assert nl.summary["basis"]["beam"]["static_corrections"] == ["static_a3"]
    assert not nl.summary["warnings"]


def test_small_amplitude_reproduces_kg(tmp_path):
    """A slow spin-up of the strip about its x2 axis to 40 rad/s (the first bending
    frequency is 51 rad/s, so the centrifugal stiffening is large) deflecting by under 1 %
    of its length: nl's stiffening comes only from B acting on its static-correction
    coordinates, kg's from K_G, and the transverse responses agree within 1e-3. A second
    run takes the operators from the cache (no finite-element work)."""
    scene = strip(tmp_path, 'hinge = {axis = [0, 1, 0], rate = "spinup(40, 4)"}', 5.0)
    kg = run(scene, "kg", tmp_path / "kg", dt=0.002)
    nl = run(scene, "nl", tmp_path / "nl", dt=0.002)
    again = run(scene, "nl", tmp_path / "again", dt=0.002)
    u3_kg, u3 = component(kg, "beam.tip.u3")[1], component(nl, "beam.tip.u3")[1]
    assert 0.002 < np.abs(u3_kg).max() < 0.01
    assert rel_l2(u3, u3_kg) < 1e-3, rel_l2(u3, u3_kg)
    no_kg = run(scene, "linear", tmp_path / "linear", dt=0.002)    # the stiffening matters
    assert rel_l2(component(no_kg, "beam.tip.u3")[1], u3_kg) > 0.1
    assert again.summary["operators_from_cache"] == {"beam": True}
    assert not nl.summary["operators_from_cache"]["beam"]
    assert np.array_equal(again.history, nl.history)


def test_buckling_is_reported_at_the_self_weight_critical_load(tmp_path):
    """The strip's frame accelerates along the strip at a_1 = 2000 t m/s^2: the inertial
    load compresses it like a column under its own weight, which buckles at
    q L^3 / EI = 7.837 (Greenhill 1881), here at t = 0.837 s. The run stops there with exit
    status 3 and says where, when and why; the rows before it are kept."""
    scene = strip(tmp_path, 'velocity = ["1000*t**2", 0, 0]', 1.2, nu=0.0, output_dt=0.01)
    res = run(scene, "nl", tmp_path / "nl")
    EI, rho_a = 2e11 * 0.05 * 0.01 ** 3 / 12, 7800 * 0.05 * 0.01
    t_cr = 7.837 * EI / rho_a / 2000
    assert res.status == 3 and not res.summary["stable"]
    reason = res.summary["reason"]
    assert reason.startswith("panel beam at t = ") and "loses definiteness" in reason
    assert "buckling" in reason and "mostly mode 1" in reason
    t_stop = float(reason.split("t = ")[1].split(" s")[0])
    assert abs(t_stop / t_cr - 1) < 0.02, (t_stop, t_cr)
    assert res.summary["panels"]["beam"]["t_reached"] == pytest.approx(t_stop, rel=1e-3)
    assert res.history[-1, 0] <= t_stop and res.history[-1, 0] > t_stop - 0.011
    assert (tmp_path / "nl" / "history.csv").exists()


def test_newton_failure_and_non_finite_motion_are_reported(tmp_path):
    """A Newton iteration that cannot converge (one iteration allowed and no tolerance, with
    a load from t = 0) and a motion that becomes NaN (sqrt of a negative number from
    t = 0.5 s) stop the run with the panel, the time and the cause, as a NumericalError;
    the rows before are kept."""
    from flexdyn.models.nl import NonlinearPanel, StepControl, output_times
    from flexdyn.models.nl_basis import nonlinear_operators
    from flexdyn.errors import NumericalError

    scene = strip(tmp_path, 'velocity = [0, 0, "100*t"]', 1.0)      # a_3 = 100 from t = 0
    panel = scene.panels["beam"]
    system = NonlinearPanel(nonlinear_operators(panel, 8, ("a3",)), scene, panel)
    strict = StepControl(max_iterations=1, newton_rtol=0.0, max_cuts=2)
    traj = system.integrate(1.0, output_times(1.0, 0.01, None), 0.01, 0.9, strict)
    assert isinstance(traj.error, NumericalError) and not traj.completed
    assert traj.error.panel == "beam" and traj.error.time == 0.0
    assert "Newton did not converge (at most 1 iterations per attempt) even after 2 " \
        "consecutive step cuts" in traj.error.cause
    assert len(traj.t) == 1 and traj.stats["step_cuts"] == 3

    rate = "10*t + sqrt(0.5 - t) - sqrt(0.5 - t)"                 # NaN from t = 0.5 s
    nan = strip(tmp_path, f'hinge = {{axis = [0, 1, 0], rate = "{rate}"}}', 1.0,
                name="nan.toml", output_dt=0.01)
    res = run(nan, "nl", tmp_path / "nan")
    assert res.status == 3
    reason = res.summary["reason"]
    assert reason.startswith("panel beam at t = ") and "motion is not finite" in reason
    assert 0.49 < float(reason.split("t = ")[1].split(" s")[0]) <= 0.5
    assert 0.48 < res.history[-1, 0] <= 0.5 and np.isfinite(res.history).all()


PLATE2 = Path(__file__).resolve().parent.parent / "demos" / "paper_two_plates" / "plate2.toml"


def test_paper_plate2_nl_is_closer_to_full_than_kg(tmp_path):
    """The paper's plate 2 (our reading: clamped along its 1.2 m edge to a hub turning about
    that edge's line at 0.1 (t - (20/pi) sin(pi t/20)) rad/s) through the first burst of
    angular acceleration (20 s, coarse 6 x 4 mesh, the same steps for every model): the
    2 mm plate deflects by 26 thicknesses at the tip, where kg, without the membrane
    stiffening, is 4 % or more off full; nl is within 0.5 %, and shows the tip's axial
    motion."""
    scene = load_scene(PLATE2, overrides={"t_end": 20.0, "output_dt": 0.1,
                                          "panels.plate2.mesh": {"nx": 6, "ny": 4, "order": 2}})
    full, nl, kg = (run(scene, model, tmp_path / model, dt=0.025) for model in ("full", "nl", "kg"))
    for c in ("center.u3", "tip.u3"):
        ref = component(full, f"plate2.{c}")[1]
        e_nl, e_kg = (rel_l2(component(r, f"plate2.{c}")[1], ref) for r in (nl, kg))
        assert e_nl < 5e-3 and e_kg > 0.03, (c, e_nl, e_kg)
    assert np.abs(component(full, "plate2.tip.u3")[1]).max() > 0.05
    assert rel_l2(component(nl, "plate2.tip.u1")[1], component(full, "plate2.tip.u1")[1]) < 0.01


RUN_NL = """
import sys
from pathlib import Path
from flexdyn import models
from flexdyn.models.driver import RunOptions
from flexdyn.input.scene import load_scene
models.run(load_scene(sys.argv[1]), RunOptions(model="nl", out=Path(sys.argv[2]), quiet=True,
                                               plots=False, use_cache=False))
"""


@pytest.mark.mpi
def test_offline_stage_under_mpirun_matches_serial(tmp_path, cache_env):
    """Modes, static corrections, modal derivatives and tensors in parallel (mpirun -n 2)
    give the serial run's history."""
    import subprocess
    import sys

    scene = strip(tmp_path, 'hinge = {axis = [0, 0.3, 1], rate = "spinup(60, 0.4)"}', 0.5,
                  output_dt=0.01)
    histories = {}
    for label, prefix in (("serial", []), ("mpi", ["mpirun", "-n", "2", "--oversubscribe"])):
        cmd = prefix + [sys.executable, "-c", RUN_NL, scene.path, tmp_path / label]
        r = subprocess.run(list(map(str, cmd)), env=cache_env, capture_output=True, text=True,
                           timeout=300)
        assert r.returncode == 0, r.stderr
        histories[label] = np.loadtxt(tmp_path / label / "history.csv", delimiter=",",
                                      skiprows=1)
    scale = np.abs(histories["serial"][:, 1:]).max()
    assert scale > 1e-4
    np.testing.assert_allclose(histories["mpi"], histories["serial"], rtol=0, atol=1e-6 * scale)


def plate1(tmp_path: Path, damping: str = "", t_end: float = 2.0):
    """The paper's plate 1 (coarse) at 4 rad/s from t = 0; ``damping``: its table."""
    from conftest import beam_scene

    return scene_file(tmp_path, beam_scene(
        length=2.0, width=1.2, thickness=0.002, nx=6, ny=4, E=7.0e10, rho=2766.0, rate="4",
        axis=(0, 1, 0), t_end=t_end, extra="output_dt = 0.01",
        panel_extra=f"damping = {damping}" if damping else ""), f"plate1{bool(damping)}.toml")


def test_abrupt_spin_is_a_transient_not_buckling(tmp_path):
    """The paper's plate 1 at 4 rad/s from t = 0 (above its first bending frequency,
    2.65 rad/s): until the centrifugal stretch has built up, and then at times while it
    rings, nl's tangent stiffness is indefinite, but not on average over 1 / omega_1 (the
    definiteness window). On its own error-controlled steps nl goes through: damped, it
    ends with the full model's centrifugal stretch of the tip; undamped, the stretch rings
    on and the stiffness is indefinite a third of the time, still no buckling. Judged step
    by step (window 0) it would stop at once as buckling."""
    from flexdyn.kinematics.motion import active_scalars
    from flexdyn.models.nl import NonlinearPanel, StepControl, output_times
    from flexdyn.models.nl_basis import nonlinear_operators

    scene = plate1(tmp_path, "{alpha = 0.0, beta = 1e-4}")
    nl = run(scene, "nl", tmp_path / "nl", rtol=1e-5)
    assert nl.status == 0 and nl.summary["stable"], nl.summary["reason"]
    assert any("not counted as buckling" in w for w in nl.summary["warnings"])
    full = run(scene, "full", tmp_path / "full", dt=0.01)
    t, u1 = component(nl, "beam.tip.u1")
    u1_full = component(full, "beam.tip.u1")[1]
    assert 1e-6 < u1_full[-1] < 3e-6                   # rho Omega^2 L^3 / 3E = 1.7e-6 m
    assert abs(u1[-1] / u1_full[-1] - 1) < 0.02, (u1[-1], u1_full[-1])
    panel = scene.panels["beam"]
    system = NonlinearPanel(nonlinear_operators(panel, 8, active_scalars(scene, panel, 2.0)),
                            scene, panel)
    traj = system.integrate(2.0, output_times(2.0, None, 0.01), None, 0.9,
                            StepControl(definiteness_window=0.0))
    assert not traj.completed and "buckling" in traj.error.cause and traj.error.time < 1e-3

    undamped = run(plate1(tmp_path), "nl", tmp_path / "undamped", rtol=1e-5)
    assert undamped.status == 0, undamped.summary["reason"]
    warning = undamped.summary["warnings"][0]
    spent, window = (float(warning.split(k)[1].split(" s")[0]) for k in ("for ", "over "))
    assert window < spent < 2.0 and "not on average" in warning   # longer than the window
