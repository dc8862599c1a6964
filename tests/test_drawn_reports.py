"""Panels drawn in gmsh in every command that refines meshes (issue 19): ``check``'s
refinement estimate (mesh.size halved) and cell quality, ``converge`` by size, ``compare
--meshes size=...``, and the ``init`` template's drawn alternative. The cell measures are
checked against cells of known shape; the refined runs against the scene loaded at the
refined size. Coarse: the shipped plate with a cutout at size 0.2 and 0.1."""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest

from conftest import ROOT, run_cli, write_scene
from flexdyn.fem.mesh_file import cell_quality

PLATE = ROOT / "meshes" / "plate_with_cutout.geo"


def plate_scene(tmp_path, size=0.2, t_end=0.1, extra=""):
    """The shipped 1.0 x 0.6 m plate with a cutout, 10 mm thick, clamped at x1 = 0 and
    spun up about its x2 axis (out-of-plane bending)."""
    return write_scene(tmp_path, textwrap.dedent(f"""\
        name = "cutout"
        t_end = {t_end}
        dt = 0.004
        [materials.al]
        E = 7e10
        nu = 0.3
        rho = 2700.0
        [frames.hub]
        hinge = {{axis = [0, 1, 0], rate = "spinup(3, {t_end})"}}
        [panels.p]
        frame = "hub"
        geometry = "{PLATE}"
        clamp = "root"
        thickness = 0.01
        material = "al"
        mesh = {{size = {size}, order = 2}}
        n_modes = 4
        monitors = {{tip = [1.0, 0.25, 0.0]}}
        """) + extra)


# --- the cell measures, on cells of known shape ----------------------------------------------

def test_cell_quality_of_known_cells():
    cube = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                     [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=float)
    slab = cube * [1.0, 0.5, 0.1]                    # a 1 x 0.5 x 0.1 brick: ratio 10
    sheared = cube.copy()
    sheared[4:, 0] += 0.9                            # top face slid by 0.9: sin(angle)
    q = cell_quality(5, np.array([cube, slab, sheared]))
    assert q.cells == 3 and q.aspect_ratio == pytest.approx(10.0, rel=1e-12)
    assert q.min_scaled_jacobian == pytest.approx(1 / np.hypot(1, 0.9), rel=1e-12)
    assert cell_quality(5, slab[None]).min_scaled_jacobian == pytest.approx(1.0, rel=1e-12)
    tangled = cube.copy()
    tangled[6] = [0.2, 0.2, 0.2]                     # a corner pushed through the cell
    assert cell_quality(5, tangled[None]).min_scaled_jacobian < 0
    regular = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
    assert cell_quality(4, regular[None]).min_scaled_jacobian == pytest.approx(1.0, rel=1e-12)
    assert cell_quality(4, regular[None]).aspect_ratio == pytest.approx(1.0, rel=1e-12)
    flat = regular.copy()
    flat[:, 2] *= 1e-3                               # a sliver
    assert cell_quality(4, flat[None]).min_scaled_jacobian < 2e-3


def test_drawn_strip_quality_is_the_box_one(tmp_path, cache_env):
    """A 1 x 0.1 x 0.004 m strip drawn 10 x 2 transfinite: cells 0.1 x 0.05 x 0.004
    (aspect 25, rectangular), read from its mesh file, as the built-in box's; with
    element = "solid" check warns that the shear locks. The drawing fixes its node counts:
    mesh.size / 2 gives the same mesh, and check says so instead of a zero estimate."""
    from test_geometry import rectangle_geo
    from flexdyn.fem.mesh import element_quality
    from flexdyn.input.scene import load_scene

    (tmp_path / "strip.geo").write_text(rectangle_geo(0, 1.0, -0.05, 0.05, 10, 2, 4))
    path = write_scene(tmp_path, textwrap.dedent("""\
        name = "strip"
        t_end = 0.1
        [materials.al]
        E = 7e10
        nu = 0.3
        rho = 2700.0
        [frames.hub]
        [panels.p]
        frame = "hub"
        geometry = "strip.geo"
        clamp = "root"
        thickness = 0.004
        material = "al"
        mesh = {size = 0.1, element = "solid"}
        n_modes = 3
        """))
    q = element_quality(load_scene(path).panels["p"])
    assert q.cells == 20 and q.aspect_ratio == pytest.approx(25.0, rel=1e-9)
    assert q.min_scaled_jacobian == pytest.approx(1.0, rel=1e-9)
    r = run_cli(["check", path, "--json", "--solver", "direct"], cache_env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    e = json.loads(r.stdout)["panels"]["p"]
    assert e["element_aspect_ratio"] == pytest.approx(25.0, rel=1e-9)
    assert e["element_quality"]["measured"] == "mesh file"
    assert any("shear locks" in w and "mesh.size" in w for w in e["warnings"])
    assert e["mesh_error"]["estimate"] is None and "same mesh" in e["mesh_error"]["reason"]


# --- the commands ----------------------------------------------------------------------------

def test_check_on_a_drawn_panel_halves_the_size(tmp_path, cache_env):
    """check refines the drawing to size 0.1: its frequency change is the one of the modes
    solved on the two meshes directly (loaded at 0.2 and at 0.1)."""
    from test_geometry import panel_modes

    path = plate_scene(tmp_path)
    r = run_cli(["check", path, "--json", "--solver", "direct"], cache_env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    e = json.loads(r.stdout)["panels"]["p"]
    err = e["mesh_error"]
    assert err["refined_mesh"] == {"size": 0.1} and err["refined_text"] == "size 0.1"
    assert np.isfinite(err["estimate"]) and err["estimate"] >= max(err["frequency_change"])
    q = e["element_quality"]
    assert q["cells"] > 0 and q["aspect_ratio"] > 1 and 0 < q["min_scaled_jacobian"] <= 1
    f0 = np.sqrt(panel_modes(path, "p", 3)[0]) / (2 * np.pi)
    (tmp_path / "fine").mkdir()
    fine = plate_scene(tmp_path / "fine", size=0.1)
    f1 = np.sqrt(panel_modes(fine, "p", 3)[0]) / (2 * np.pi)
    np.testing.assert_allclose(err["frequency_change"], np.abs(f0 - f1) / f1, rtol=1e-6)
    text = run_cli(["check", path, "--solver", "direct"], cache_env, cwd=tmp_path).stdout
    assert "against size 0.1" in text and "smallest scaled Jacobian" in text


def test_converge_on_a_drawn_panel_refines_by_size(tmp_path, cache_env):
    """Two levels, size 0.2 and 0.1: level 1 is the scene loaded at size 0.1, run on level
    0's step (its peak equals a direct kg run there)."""
    from flexdyn import models
    from flexdyn.models.driver import RunOptions
    from flexdyn.input.scene import load_scene

    path = plate_scene(tmp_path)
    out = tmp_path / "conv"
    r = run_cli(["converge", path, "--model", "kg", "--levels", "2", "--out", out, "--json"],
                cache_env, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    report = json.loads((out / "converge.json").read_text())
    assert [lv["mesh"]["p"]["size"] for lv in report["levels"]] == [0.2, 0.1]
    cells = [lv["cells"]["p"] for lv in report["levels"]]
    assert cells[1] > cells[0]
    assert report["effective_ratios"]["p"] == [pytest.approx((cells[1] / cells[0]) ** 0.5)]
    u3 = report["panels"]["p"]["monitors"]["tip"]["u3"]["peak"]
    assert len(u3["values"]) == 2 and u3["estimate"]["differences"][0] != 0
    fine = load_scene(path, overrides={"panels.p.mesh.size": 0.1})
    res = models.run(fine, RunOptions(model="kg", out=tmp_path / "direct", plots=False,
                                      quiet=True))
    direct = np.abs(res.history[:, res.columns.index("p.tip.u3") + 1]).max()
    assert u3["values"][1] == pytest.approx(direct, rel=1e-9)
    assert "size 0.1" in (out / "converge.md").read_text()


def test_compare_meshes_with_drawn_sizes(tmp_path, cache_env):
    path = plate_scene(tmp_path, t_end=0.02)
    out = tmp_path / "cmp"
    r = run_cli(["compare", path, "--meshes", "size=0.2,0.1", "--models", "kg", "--modes", "4",
                 "--out", out, "--json", "--solver", "direct"], cache_env, cwd=tmp_path,
                timeout=300)
    assert r.returncode == 0, r.stderr
    report = json.loads((out / "report.json").read_text())
    assert [m["mesh"] for m in report["meshes"]] == ["size0.2", "size0.1"]
    assert [m["size"] for m in report["meshes"]] == [0.2, 0.1]
    assert report["ratio"] == pytest.approx(2) and report["drawn_panels"] == ["p"]
    kg = [e for e in report["entries"] if e["model"] == "kg"]
    assert len(kg) == 2 and all(np.isfinite(e["model_error"]) for e in kg)
    assert report["meshes"][0]["difference_to_finest"] > 0
    for m in report["meshes"]:
        summary = json.loads((out / m["out"] / "full" / "summary.json").read_text())
        assert summary["stable"]
    assert "sizeS: every drawn panel's mesh.size" in (out / "report.md").read_text()


@pytest.mark.parametrize("text, says", [("10x6,20x12", "drawn"), ("size=0.1,0.2", "refine"),
                                        ("factor=1,1.5", "whole")])
def test_bad_meshes_for_a_drawing_exit_2(text, says, tmp_path, cache_env):
    path = plate_scene(tmp_path)
    r = run_cli(["compare", path, "--meshes", text, "--models", "kg", "--out", tmp_path / "c"],
                cache_env, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--meshes" in lines[0] and says in lines[0]
    assert not (tmp_path / "c").exists()


def test_factor_meshes_refine_boxes_and_drawings():
    from types import SimpleNamespace

    from flexdyn.reports.mesh_sweep import Factor, Size, common_ratio, parse_meshes

    assert parse_meshes("factor=1,2,4") == [Factor(1), Factor(2), Factor(4)]
    assert parse_meshes("size=0.1, 0.05") == [Size(0.1), Size(0.05)]
    assert common_ratio(parse_meshes("size=0.1,0.05,0.025")) == pytest.approx(2)
    assert common_ratio(parse_meshes("factor=1,2,3")) is None
    box = SimpleNamespace(name="b", geometry=None, mesh=SimpleNamespace(nx=10, ny=6))
    drawn = SimpleNamespace(name="d", geometry=object(), mesh=SimpleNamespace(size=0.1))
    assert Factor(2).keys(box) == {"nx": 20, "ny": 12}
    assert Factor(2).keys(drawn) == {"size": 0.05}


def test_init_template_shows_the_drawn_alternative(tmp_path):
    from flexdyn.input.scene import load_scene
    from flexdyn.input.template import write_template

    path = write_template(str(tmp_path / "t"))
    text = path.read_text()
    for line in ('# geometry = "', '# clamp = "', "# size = "):
        assert line in text
    assert "Panels drawn in gmsh" in text
    assert load_scene(path).panels["blade"].geometry is None     # still the box
