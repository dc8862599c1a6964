"""Seeing the motion: reduced-run fields (XDMF), headless rendering, the scene template.

The fields are checked against the run's own monitor history (u = Phi q at the tip node
must equal the tip columns of history.csv, which come from the cached operators), the
pictures by their size and by how much of them the panels cover.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import DEMOS, run_cli

from flexdyn.input import schema
from flexdyn.output import read_history

BEAM = DEMOS / "spinup_beam" / "scene.toml"
pytest.importorskip("pyvista")


@pytest.fixture(scope="module")
def beam_run(tmp_path_factory, cache_env):
    """The spin-up beam, 2 s, 4 modes, with --fields."""
    out = tmp_path_factory.mktemp("viz") / "beam-kg"
    r = run_cli(["run", BEAM, "--model", "kg", "--n", 4, "--t-end", 2, "--fields",
                 "--no-plots", "--out", out], cache_env)
    assert r.returncode == 0, r.stderr
    return out


def _image(path):
    from PIL import Image

    return Image.open(path)


def _footprint(path) -> np.ndarray:
    """Mask of the pixels that are not the (white) background."""
    rgb = np.asarray(_image(path).convert("RGB")).astype(int)
    return np.abs(rgb - 255).sum(axis=2) > 30


def test_fields_load_in_meshio_and_match_the_history(beam_run):
    import meshio

    reader = meshio.xdmf.TimeSeriesReader(str(beam_run / "fields_beam.xdmf"))
    points, cells = reader.read_points_cells()
    _, history = read_history(beam_run / "history.csv")
    assert reader.num_steps == len(history)
    assert points.shape == (41 * 3 * 3, 3)  # 20 x 1 x 1 hexahedra of order 2
    assert cells[0].type == "hexahedron27"
    tip = int(np.argmin(np.linalg.norm(points - [10.0, 0.0, 0.0], axis=1)))
    worst = 0.0
    for k in range(reader.num_steps):
        t, point_data, _ = reader.read_data(k)
        assert t == pytest.approx(history[k, 0], abs=1e-12)
        worst = max(worst, np.abs(point_data["u"][tip] - history[k, 1:4]).max())
    peak = np.abs(history[:, 1:4]).max()
    assert peak > 1e-3 and worst <= 1e-9 * peak


def test_render_png_size_panels_and_scale(beam_run, cache_env, tmp_path):
    small, large = tmp_path / "small.png", tmp_path / "large.png"
    for path, scale in ((small, "1e-6"), (large, "100")):
        r = run_cli(["render", beam_run, "--time", 1.5, "--scale", scale, "--size", "320x240",
                     "--out", path], cache_env)
        assert r.returncode == 0, r.stderr
        assert _image(path).size == (320, 240)
    a, b = _footprint(small), _footprint(large)
    assert a.sum() > 500 and b.sum() > 500
    # the thin beam bends in its plane: its pixels move rather than grow in number
    assert (a ^ b).sum() > 0.2 * min(a.sum(), b.sum()), ((a ^ b).sum(), a.sum(), b.sum())


def test_render_gif_has_frames(beam_run, cache_env, tmp_path):
    path = tmp_path / "beam.gif"
    r = run_cli(["render", beam_run, "--frames", 6, "--size", "160x120", "--out", path],
                cache_env)
    assert r.returncode == 0, r.stderr
    image = _image(path)
    assert image.n_frames == 6 and image.size == (160, 120)


def test_render_reduced_run_without_fields(cache_env, tmp_path):
    """A reduced run made without --fields keeps its modal coordinates; ``render`` rebuilds
    u = Phi q from them with recomputed modes, and the rebuilt field at the tip equals the
    run's tip history. Without modal coordinates either, it says how to get a field."""
    import meshio

    out = tmp_path / "plain"
    assert run_cli(["run", BEAM, "--n", 4, "--t-end", 1.0, "--no-plots", "--out", out],
                   cache_env).returncode == 0
    assert not (out / "fields_beam.xdmf").exists() and (out / "modal_beam.npz").exists()
    r = run_cli(["render", out, "--size", "160x120", "--out", tmp_path / "x.png"], cache_env)
    assert r.returncode == 0, r.stderr
    assert _image(tmp_path / "x.png").size == (160, 120)
    reader = meshio.xdmf.TimeSeriesReader(str(out / "fields_beam.xdmf"))
    points, _ = reader.read_points_cells()
    _, history = read_history(out / "history.csv")
    tip = int(np.argmin(np.linalg.norm(points - [10.0, 0.0, 0.0], axis=1)))
    u = np.array([reader.read_data(k)[1]["u"][tip] for k in range(reader.num_steps)])
    peak = np.abs(history[:, 1:4]).max()
    assert u.shape == (len(history), 3) and peak > 1e-4
    np.testing.assert_allclose(u, history[:, 1:4], rtol=0, atol=1e-9 * peak)

    for f in out.glob("fields_beam.*"):
        f.unlink()
    (out / "modal_beam.npz").unlink()
    r = run_cli(["render", out, "--out", tmp_path / "y.png"], cache_env)
    assert r.returncode == 2
    assert "--fields" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "y.png").exists()


def test_init_writes_a_scene_that_runs_and_is_not_overwritten(cache_env, tmp_path):
    r = run_cli(["init", "rotor"], cache_env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    path = tmp_path / "rotor.toml"
    text = path.read_text()
    for table in (schema.SCENE, schema.MATERIAL, schema.FRAME, schema.HINGE, schema.PANEL,
                  schema.MESH):
        for key in table.keys:
            assert f"{key.name} = " in text or f"--- {key.name}:" in text, key.name
    r = run_cli(["init", "rotor"], cache_env, cwd=tmp_path)
    assert r.returncode == 2 and "exists" in r.stderr
    assert path.read_text() == text
    r = run_cli(["run", path, "--t-end", 0.5, "--no-plots", "--out", tmp_path / "run"],
                cache_env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr


def test_readme_pictures_script_runs(cache_env, tmp_path):
    """The script that makes the README's pictures runs (into a scratch folder here)."""
    import subprocess
    import sys

    from conftest import DEMOS

    r = subprocess.run([sys.executable, str(DEMOS / "paper_two_plates" / "make_pictures.py"),
                        "--docs", str(tmp_path), "--size", "400x300"], env=cache_env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert pngs == ["paper_two_plates.png", "paper_two_plates_error.png",
                    "paper_two_plates_fig4.png", "paper_two_plates_fig5.png"]
    assert all((tmp_path / p).stat().st_size > 5000 for p in pngs)
