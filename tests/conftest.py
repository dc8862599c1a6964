"""Shared fixtures: isolated mesh/operator caches and a CLI runner."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DEMOS = ROOT / "demos"


@pytest.fixture(scope="session")
def cache_env(tmp_path_factory):
    """Environment with session-wide temporary mesh and operator caches."""
    base = tmp_path_factory.mktemp("flexdyn-cache")
    env = dict(os.environ)
    env["FLEXDYN_MESH_DIR"] = str(base / "meshes")
    env["FLEXDYN_CACHE_DIR"] = str(base / "operators")
    env["OMPI_ALLOW_RUN_AS_ROOT"] = "1"
    env["OMPI_ALLOW_RUN_AS_ROOT_CONFIRM"] = "1"
    env["OMPI_MCA_rmaps_base_oversubscribe"] = "1"
    return env


@pytest.fixture(autouse=True)
def _isolated_caches(cache_env, monkeypatch):
    for key in ("FLEXDYN_MESH_DIR", "FLEXDYN_CACHE_DIR"):
        monkeypatch.setenv(key, cache_env[key])


def run_cli(args, env, cwd=None, mpi: int = 0, timeout: float = 600):
    """Run ``flexdyn ARGS`` in a subprocess (optionally under mpirun)."""
    cmd = [sys.executable, "-m", "flexdyn.cli", *map(str, args)]
    if mpi:
        cmd = ["mpirun", "-n", str(mpi), "--oversubscribe"] + cmd
    return subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout)


def write_scene(directory: Path, text: str, name: str = "scene.toml") -> Path:
    path = Path(directory) / name
    path.write_text(textwrap.dedent(text))
    return path


def beam_scene(length=1.0, width=0.02, thickness=0.01, nx=40, ny=1, layers=1, order=2,
               E=2e11, nu=0.3, rho=7800.0, rate="0", axis=(0, 0, 1), t_end=1.0,
               n_modes=8, extra="", panel_extra="", frame: str | None = None) -> str:
    """A clamped beam-like panel on a hub hinged about ``axis`` at ``rate`` (``frame``:
    the hub's own keys instead; ``extra``: top-level keys, ``panel_extra``: the panel's)."""
    frame = frame or f'hinge = {{axis = [{axis[0]}, {axis[1]}, {axis[2]}], rate = "{rate}"}}'
    return f"""
    name = "beam"
    t_end = {t_end}
    {extra}
    [materials.m]
    E = {E}
    nu = {nu}
    rho = {rho}
    [frames.hub]
    {frame}
    [panels.beam]
    frame = "hub"
    length = {length}
    width = {width}
    thickness = {thickness}
    material = "m"
    mesh = {{nx = {nx}, ny = {ny}, layers = {layers}, order = {order}}}
    monitors = {{tip = [{length}, 0, 0]}}
    n_modes = {n_modes}
    {panel_extra}
    """


def run_stable(path, model: str, out, **options):
    """Run ``model`` on the scene file in-process (no plots, quiet); it must end stable."""
    from flexdyn import models
    from flexdyn.input.scene import load_scene
    from flexdyn.models.driver import RunOptions

    result = models.run(load_scene(path), RunOptions(model=model, out=out, plots=False,
                                                     quiet=True, **options))
    assert result.status == 0, result.summary["reason"]
    return result


def column(result, name: str):
    """A history column of a ``RunResult`` by name (data[:, 0] is t)."""
    return result.history[:, 1 + result.columns.index(name)]


def geo_parameters(path) -> dict:
    """The numeric assignments ``NAME = VALUE;`` of a .geo file."""
    return {k: float(v) for k, v in
            re.findall(r"\b([A-Z][A-Z0-9]*)\s*=\s*([-+0-9.eE]+)\s*;", path.read_text())}
