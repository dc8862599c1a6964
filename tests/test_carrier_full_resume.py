"""``--resume`` of a full run under a dynamic frame: stopped (as by Ctrl-C) mid-run, then
resumed from its checkpoint (the panels' states and Jacobians, the frame's state and
attitude reference, the Schur complement in use, the error control's state), the history
is that of an uninterrupted run bit for bit, with the same Newton iterations and steps:
a torque-driven hinge at fixed steps (its beam with a tip mass and a point force), the
same with error-controlled steps, and a free body."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import write_scene
from flexdyn.input.scene import load_scene
from flexdyn.models import checkpoint
from flexdyn.models.driver import RunOptions
from flexdyn.models.full import run_full
from test_carrier_full import ATTACHED
from test_carrier_full_adaptive import SLEW
from test_free_body import TUMBLE


@pytest.fixture
def env(tmp_path, monkeypatch):
    monkeypatch.setenv("FLEXDYN_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("FLEXDYN_MESH_DIR", str(tmp_path / "meshes"))


def _stopped_and_resumed(tmp_path, monkeypatch, text: str, stop: int, **options):
    """(the uninterrupted run, the resumed one): the second run stops at the ``stop``-th
    check for Ctrl-C (``InterruptFlag.requested``: after every fixed step, or at the
    outputs of error-controlled steps), then resumes."""
    scene = load_scene(write_scene(tmp_path, text))
    opts = RunOptions(model="full", quiet=True, plots=False, **options)
    whole = run_full(scene, RunOptions(**{**opts.__dict__, "out": tmp_path / "whole"}))
    calls = {"n": 0}

    def requested(self):
        calls["n"] += 1
        return calls["n"] == stop

    with monkeypatch.context() as m, pytest.raises(KeyboardInterrupt):
        m.setattr(checkpoint.InterruptFlag, "requested", requested)
        run_full(scene, RunOptions(**{**opts.__dict__, "out": tmp_path / "stopped"}))
    resumed = run_full(scene, RunOptions(quiet=True, plots=False), resume=tmp_path / "stopped")
    assert resumed.summary["resumed"] and not whole.summary["resumed"]
    return whole, resumed


def _same(whole, resumed) -> None:
    assert resumed.columns == whole.columns
    assert np.array_equal(resumed.history, whole.history)
    for key in ("iterations", "jacobian_factorizations", "steps"):
        assert resumed.summary["newton"][key] == whole.summary["newton"][key], key
    assert resumed.summary["time_steps"] == whole.summary["time_steps"]


def test_resume_under_a_torque_driven_hinge(tmp_path, env, monkeypatch):
    """Stopped after step 43 of 75 (between rows), the beam with a tip mass and a force."""
    _same(*_stopped_and_resumed(tmp_path, monkeypatch, ATTACHED, 43, t_end=0.15))


def test_resume_of_error_controlled_steps(tmp_path, env, monkeypatch):
    """rtol = 1e-2 on the slew's first 0.4 s (39 steps, 5 Jacobians), stopped at the
    eighth output."""
    _same(*_stopped_and_resumed(tmp_path, monkeypatch, SLEW, 8, t_end=0.4, rtol=1e-2))


def test_resume_of_a_free_body(tmp_path, env, monkeypatch):
    """The tumbling bus with its wing (the attitude's reference in the checkpoint)."""
    whole, resumed = _stopped_and_resumed(tmp_path, monkeypatch,
                                          TUMBLE.format(t_end=0.1, dt=2e-3), 27)
    _same(whole, resumed)
    assert np.abs(whole.history[:, 1 + whole.columns.index("bus.q1")]).max() > 1e-3
