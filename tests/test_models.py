"""The model registry and the one run driver: every registered model on one tiny scene."""

import json

import numpy as np
import pytest

from conftest import beam_scene, write_scene
from flexdyn import models, output
from flexdyn.models.driver import SUMMARY_KEYS, RunOptions
from flexdyn.input.scene import load_scene

# a 1 m steel strip on a hub spun up to 6 rad/s in 1 s: quick for every model
TINY = dict(nx=8, n_modes=4, t_end=1.0, rate="spinup(6, 1.0)", width=0.05, thickness=0.01)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return load_scene(write_scene(tmp_path_factory.mktemp("tiny"), beam_scene(**TINY)))


@pytest.fixture(scope="module")
def runs(tiny, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    return {name: models.run(tiny, RunOptions(model=name, out=out / name, quiet=True,
                                              plots=False, dt=0.01 if name == "full" else None))
            for name in models.names()}


def test_registry_lists_every_model_once_with_its_capabilities():
    assert set(models.names()) >= {"linear", "kg", "nl", "full"}
    assert models.reference().name == "full"
    axial = {m.name for m in models.REGISTRY.values() if m.capabilities.axial_shortening}
    assert axial == {"nl", "full"}                     # compare.REPRESENTS, now capabilities
    with pytest.raises(ValueError):
        models.register(models.get("kg"))
    from flexdyn.errors import InputError
    with pytest.raises(InputError, match="choose from linear, kg, nl, full"):
        models.get("quadratic")


def test_every_model_runs_through_the_driver_with_the_same_summary_keys(runs, tiny):
    """Same files and core keys for every model; the tip deflection of every model agrees
    with the full model's (a small-amplitude spin-up: all models are accurate here)."""
    ref = runs["full"]
    tip = ref.columns.index("beam.tip.u2") + 1
    for name, res in runs.items():
        assert res.status == 0, res.summary["reason"]
        on_disk = json.loads((res.out / "summary.json").read_text())
        assert set(SUMMARY_KEYS) <= set(on_disk), name
        assert set(models.get(name).summary_fields) <= set(on_disk), name
        assert on_disk["model"] == name and on_disk["t_reached"] == pytest.approx(1.0)
        assert set(on_disk["panels"]) == set(tiny.panels)
        columns, data = output.read_history(res.out / "history.csv")
        assert columns[:3] == ["beam.tip.u1", "beam.tip.u2", "beam.tip.u3"]
        u = np.interp(ref.history[:, 0], data[:, 0], data[:, columns.index("beam.tip.u2") + 1])
        u_ref = ref.history[:, tip]
        assert np.abs(u_ref).max() > 1e-5
        assert np.linalg.norm(u - u_ref) / np.linalg.norm(u_ref) < 0.05, name


def test_rtol_steps_kg_with_error_control(tiny, tmp_path):
    """--rtol on kg: far fewer steps than the fixed default step, the same tip history
    within the tolerance's order, and the step statistics per panel in summary.json."""
    fixed = models.run(tiny, RunOptions(model="kg", out=tmp_path / "fixed", quiet=True,
                                        plots=False, dt=1e-4))
    adaptive = models.run(tiny, RunOptions(model="kg", out=tmp_path / "rtol", quiet=True,
                                           plots=False, dt=1e-4, rtol=1e-4))
    p = adaptive.summary["time_steps"]["beam"]
    assert adaptive.summary["rtol"] == 1e-4
    assert {"steps", "rejected_steps", "smallest_step", "largest_step"} <= set(p)
    assert p["steps"] < fixed.summary["time_steps"]["beam"]["steps"] / 4   # ~2000 of 10000
    assert p["smallest_step"] <= p["largest_step"]
    j = fixed.columns.index("beam.tip.u2") + 1
    y, y_ref = adaptive.history[:, j], fixed.history[:, j]
    assert adaptive.history.shape == fixed.history.shape
    assert np.linalg.norm(y - y_ref) / np.linalg.norm(y_ref) < 1e-2


def test_nl_run_renders_its_rebuilt_basis(runs):
    """An nl run keeps modal_PANEL.npz; its enriched basis is rebuilt from the basis options
    and reproduces the run's monitor values (no mismatch warning) in fields_PANEL.xdmf."""
    from flexdyn.models.fields import read_modal, reconstruct_fields

    out = runs["nl"].out
    modal = read_modal(out / "modal_beam.npz")
    assert modal["basis"]["n_modes"] == 4
    assert modal["q"].shape[1] == runs["nl"].summary["basis"]["beam"]["size"] > 4
    assert reconstruct_fields(out) == []
    assert (out / "fields_beam.xdmf").is_file()


def test_a_model_that_raises_ends_with_status_3_and_keeps_its_rows(tiny, tmp_path):
    """The one status policy (driver.failed_result): a model whose online loop raises a
    NumericalError after writing rows returns status 3; history.csv keeps the rows and
    summary.json names the panel, the time and the cause."""
    from flexdyn.models import driver
    from flexdyn.errors import NumericalError

    def run(scene, opts):
        setup = driver.begin(scene, opts)
        data = np.array([[0.0, 0.0, 0.0, 0.0], [0.5, 1e-3, 2e-3, 0.0]])
        driver.write_history(setup.out, ["beam.tip.u1", "beam.tip.u2", "beam.tip.u3"], data)
        raise NumericalError("beam", 0.5, "Newton did not converge")

    models.register(models.Model("raising", "raises after two rows", models.Capabilities(),
                                 own_run=lambda scene, opts, resume: run(scene, opts)))
    try:
        res = models.run(tiny, RunOptions(model="raising", out=tmp_path / "r", quiet=True))
    finally:
        del models.REGISTRY["raising"]
    assert res.status == 3
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert set(SUMMARY_KEYS) <= set(summary)
    assert not summary["stable"] and "panel beam at t = 0.5 s: Newton" in summary["reason"]
    assert summary["t_reached"] == 0.5 and not summary["panels"]["beam"]["stable"]
    assert output.read_history(tmp_path / "r" / "history.csv")[1].shape == (2, 4)
