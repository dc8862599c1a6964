"""Panels drawn in gmsh (issue 19, part 1): the drawn box against the built-in one, a tapered
strip against an independent 1D Euler-Bernoulli model, the rigid-limit drive torque of a
plate with a cutout against rho int r^2 dV of its drawn dimensions, bad drawings through
the command line, and every drawing shipped in meshes/. Coarse meshes (the file runs in
well under two minutes on 2 cores)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from conftest import ROOT, geo_parameters, run_cli, write_scene
from flexdyn import models
from flexdyn.models.driver import RunOptions
from flexdyn.input.scene import load_scene

MESHES = ROOT / "meshes"


def panel_modes(path, name, n):
    """(eigenvalues, mode vectors as (nodes, 3) arrays, node coordinates) of one panel."""
    from flexdyn.fem import compat
    from flexdyn.fem.modes import build_panel_model, solve_modes

    model = build_panel_model(load_scene(path).panels[name], solver="direct")
    modes = solve_modes(model, n)
    x, _ = compat.owned_nodes(model.V)
    return modes.eigenvalues, [v.array.reshape(-1, 3).copy() for v in modes.vectors], x


def kg_history(path, out):
    scene = load_scene(path)
    result = models.run(scene, RunOptions(model="kg", out=out, plots=False, quiet=True))
    assert result.summary["stable"], result.summary["reason"]
    return result.columns, result.history


def rectangle_geo(x0, x1, y0, y1, nx, ny, clamp_line, along_x2=False):
    """A transfinite rectangle [x0, x1] x [y0, y1] of nx x ny quadrangles (nx along the
    strip's length: x1, or x2 if ``along_x2``), the side ``clamp_line`` (1: y = y0,
    2: x = x1, 3: y = y1, 4: x = x0) in the physical curve "root"."""
    n13, n24 = (ny, nx) if along_x2 else (nx, ny)
    return textwrap.dedent(f"""\
        Point(1) = {{{x0}, {y0}, 0}}; Point(2) = {{{x1}, {y0}, 0}};
        Point(3) = {{{x1}, {y1}, 0}}; Point(4) = {{{x0}, {y1}, 0}};
        Line(1) = {{1, 2}}; Line(2) = {{2, 3}}; Line(3) = {{3, 4}}; Line(4) = {{4, 1}};
        Curve Loop(1) = {{1, 2, 3, 4}}; Plane Surface(1) = {{1}};
        Transfinite Curve{{1, 3}} = {n13 + 1}; Transfinite Curve{{2, 4}} = {n24 + 1};
        Transfinite Surface{{1}}; Recombine Surface{{1}};
        Physical Curve("root") = {{{clamp_line}}};
        """)


def strip_scene(panel_keys: str, monitor, t_end=0.4) -> str:
    return textwrap.dedent(f"""\
        name = "strip"
        t_end = {t_end}
        dt = 0.004
        [materials.al]
        E = 7e10
        nu = 0.3
        rho = 2700.0
        [frames.hub]
        hinge = {{axis = [0, 0, 1], rate = "spinup(3, 0.4)"}}
        [panels.p]
        frame = "hub"
        thickness = 0.01
        material = "al"
        monitors = {{tip = [{monitor[0]}, {monitor[1]}, 0.0]}}
        n_modes = 6
        """) + textwrap.dedent(panel_keys)


# --- (a) the drawn box is the box ------------------------------------------------------------

def test_drawn_box_is_the_built_in_box_and_its_kg_history(tmp_path):
    """The strip 1 x 0.1 x 0.01 m, 10 x 2 x 1 Q2 sri, as the built-in box and drawn as a
    .geo clamped along x1 = 0: the same frequencies and (spun up in kg) the same monitor,
    clamp-load and torque histories to round-off; its length scale is the box's length."""
    (tmp_path / "strip.geo").write_text(rectangle_geo(0, 1.0, -0.05, 0.05, 10, 2, 4))
    box = write_scene(tmp_path, strip_scene("length = 1.0\nwidth = 0.1\nmesh = {nx = 10, ny = 2}\n",
                                            (1.0, 0.05)), "box.toml")
    drawn = write_scene(tmp_path, strip_scene('geometry = "strip.geo"\nclamp = "root"\n',
                                              (1.0, 0.05)), "drawn.toml")
    panel = load_scene(drawn).panels["p"]
    assert panel.length == pytest.approx(1.0, rel=1e-12)
    assert panel.mesh.element == "sri"
    lam_box = panel_modes(box, "p", 6)[0]
    lam_drawn = panel_modes(drawn, "p", 6)[0]
    np.testing.assert_allclose(lam_drawn, lam_box, rtol=1e-9)
    cols, h_box = kg_history(box, tmp_path / "kbox")
    cols_d, h_drawn = kg_history(drawn, tmp_path / "kdrawn")
    assert cols == cols_d
    # round-off relative to the peak of each kind (displacements, forces, moments)
    kinds = [".u" if ".u" in c else ".F" if ".F" in c else "M" for c in cols]
    for kind in set(kinds):
        j = 1 + np.flatnonzero(np.array(kinds) == kind)
        scale = np.abs(h_box[:, j]).max()
        assert np.abs(h_drawn[:, j] - h_box[:, j]).max() <= 1e-9 * scale, kind


def test_strip_drawn_along_x2_off_the_origin_has_the_box_frequencies(tmp_path):
    """The same strip drawn along x2 (0 <= x2 <= 1, 0.25 <= x1 <= 0.35), clamped at x2 = 0:
    the box's frequencies."""
    (tmp_path / "strip2.geo").write_text(rectangle_geo(0.25, 0.35, 0, 1.0, 10, 2, 1,
                                                       along_x2=True))
    box = write_scene(tmp_path, strip_scene("length = 1.0\nwidth = 0.1\nmesh = {nx = 10, ny = 2}\n",
                                            (1.0, 0.0)), "box.toml")
    drawn = write_scene(tmp_path, strip_scene('geometry = "strip2.geo"\nclamp = "root"\n',
                                              (0.3, 1.0)), "drawn2.toml")
    assert load_scene(drawn).panels["p"].length == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(panel_modes(drawn, "p", 6)[0], panel_modes(box, "p", 6)[0],
                               rtol=1e-9)


# --- (b) a tapered strip against a 1D Euler-Bernoulli model -----------------------------------

def tapered_beam_omegas(L, b0, b1, t, E, rho, n, elements=200):
    """The lowest n bending frequencies (rad/s) of a clamped-free Euler-Bernoulli beam of
    rectangular section b(x) x t, b linear from b0 (x = 0) to b1 (x = L): EI = E b t^3 / 12,
    rho A = rho b t; cubic Hermite elements, Gauss quadrature exact for the linear b."""
    h = L / elements
    g, w = np.polynomial.legendre.leggauss(4)
    s, w = (g + 1) / 2, w / 2                       # on [0, 1]
    N = np.stack([1 - 3 * s**2 + 2 * s**3, h * (s - 2 * s**2 + s**3),
                  3 * s**2 - 2 * s**3, h * (-s**2 + s**3)])
    B = np.stack([-6 + 12 * s, h * (-4 + 6 * s), 6 - 12 * s, h * (-2 + 6 * s)]) / h**2
    size = 2 * (elements + 1)
    K, M = np.zeros((size, size)), np.zeros((size, size))
    for e in range(elements):
        b = b0 + (b1 - b0) * (e + s) * h / L
        ke = (B * (E * b * t**3 / 12 * w * h)) @ B.T
        me = (N * (rho * b * t * w * h)) @ N.T
        dofs = slice(2 * e, 2 * e + 4)
        K[dofs, dofs] += ke
        M[dofs, dofs] += me
    lam = scipy.linalg.eigh(K[2:, 2:], M[2:, 2:], eigvals_only=True, subset_by_index=[0, n - 1])
    return np.sqrt(lam)


def test_tapered_strip_matches_a_1d_euler_bernoulli_model(tmp_path):
    """A strip 1 m long, width 0.05 m at the root to 0.025 m at the tip (length / root width
    = 20), 2 mm thick, nu = 0: its first three flapwise (x3) frequencies within 0.5 % of the
    tapered Euler-Bernoulli beam (``tapered_beam_omegas``). Flapwise modes are picked by
    their shapes (u3 dominant), the in-plane chordwise mode lying among them."""
    L, b0, b1, t, E, rho = 1.0, 0.05, 0.025, 0.002, 7e10, 2700.0
    (tmp_path / "taper.geo").write_text(textwrap.dedent(f"""\
        Point(1) = {{0, {-b0 / 2}, 0}}; Point(2) = {{{L}, {-b1 / 2}, 0}};
        Point(3) = {{{L}, {b1 / 2}, 0}}; Point(4) = {{0, {b0 / 2}, 0}};
        Line(1) = {{1, 2}}; Line(2) = {{2, 3}}; Line(3) = {{3, 4}}; Line(4) = {{4, 1}};
        Curve Loop(1) = {{1, 2, 3, 4}}; Plane Surface(1) = {{1}};
        Transfinite Curve{{1, 3}} = 41; Transfinite Curve{{2, 4}} = 3;
        Transfinite Surface{{1}}; Recombine Surface{{1}};
        Physical Curve("root") = {{4}};
        """))
    path = write_scene(tmp_path, f"""
        name = "taper"
        t_end = 1.0
        [materials.m]
        E = {E}
        nu = 0.0
        rho = {rho}
        [frames.base]
        [panels.strip]
        frame = "base"
        geometry = "taper.geo"
        clamp = "root"
        thickness = {t}
        material = "m"
        """)
    lam, vectors, _ = panel_modes(path, "strip", 8)
    flap = [np.sqrt(v) for v, u in zip(lam, vectors)
            if np.linalg.norm(u[:, 2]) > 0.9 * np.linalg.norm(u)]
    expected = tapered_beam_omegas(L, b0, b1, t, E, rho, 3)
    assert len(flap) >= 3
    np.testing.assert_allclose(flap[:3], expected, rtol=5e-3)


# --- (c) rigid limit: the drive torque of a plate with a cutout -------------------------------

def test_plate_with_cutout_rigid_drive_torque(tmp_path):
    """The shipped plate with a circular cutout, very stiff, on an arm at radius r0 of a
    hub spun up about x3 (its normal) in 1 s: the drive torque is alpha rho t int r^2 dA,
    the integral over the rectangle minus the disc of the drawn dimensions."""
    geo = MESHES / "plate_with_cutout.geo"
    d = geo_parameters(geo)
    L, W, R, XC, YC = d["L"], d["W"], d["R"], d["XC"], d["YC"]
    r0, t, rho = 0.3, 0.005, 1000.0
    path = write_scene(tmp_path, f"""
        name = "cutout"
        t_end = 1.0
        dt = 0.002
        output_dt = 0.01
        [materials.stiff]
        E = 1e13
        nu = 0.3
        rho = {rho}
        [frames.hub]
        hinge = {{axis = [0, 0, 1], rate = "spinup(2, 1)"}}
        [panels.plate]
        frame = "hub"
        origin = [{r0}, 0, 0]
        geometry = "{geo}"
        clamp = "root"
        thickness = {t}
        material = "stiff"
        mesh = {{size = 0.1}}
        n_modes = 4
        """)
    cols, data = kg_history(path, tmp_path / "kg")
    x0, x1 = r0, r0 + L
    rectangle = W * (x1**3 - x0**3) / 3 + L * W**3 / 12
    disc = np.pi * R**2 * ((r0 + XC) ** 2 + YC**2) + np.pi * R**4 / 2
    inertia = rho * t * (rectangle - disc)
    tt = data[:, 0]
    alpha = 2.0 * (1 - np.cos(2 * np.pi * tt)) * (tt < 1)
    tau = data[:, 1 + cols.index("hub.torque")]
    assert np.abs(tau - inertia * alpha).max() < 2e-3 * inertia * alpha.max()


# --- (d) bad drawings: exit 2, one line, nothing written --------------------------------------

SURFACE = rectangle_geo(0, 1.0, -0.05, 0.05, 4, 1, 4)
NO_SURFACE = "Point(1) = {0, 0, 0}; Point(2) = {1, 0, 0}; Line(1) = {1, 2};\n"
# two volumes (apart: gmsh 4.8 aborts on pyramids between them): a recombined (hexahedral)
# extrusion and a tetrahedral one
MIXED = textwrap.dedent("""\
    Point(1) = {0, 0, 0}; Point(2) = {1, 0, 0}; Point(3) = {1, 0.1, 0}; Point(4) = {0, 0.1, 0};
    Line(1) = {1, 2}; Line(2) = {2, 3}; Line(3) = {3, 4}; Line(4) = {4, 1};
    Curve Loop(1) = {1, 2, 3, 4}; Plane Surface(1) = {1};
    Transfinite Curve{1, 2, 3, 4} = 3; Transfinite Surface{1}; Recombine Surface{1};
    a[] = Extrude {0, 0, 0.05} { Surface{1}; Layers{1}; Recombine; };
    Point(101) = {2, 0, 0}; Point(102) = {3, 0, 0}; Point(103) = {3, 0.1, 0};
    Point(104) = {2, 0.1, 0};
    Line(101) = {101, 102}; Line(102) = {102, 103}; Line(103) = {103, 104};
    Line(104) = {104, 101};
    Curve Loop(101) = {101, 102, 103, 104}; Plane Surface(101) = {101};
    b[] = Extrude {0, 0, 0.05} { Surface{101}; };
    Physical Surface("root") = {a[5]};
    """)
# triangles extruded in layers: prisms
PRISMS = textwrap.dedent("""\
    Point(1) = {0, 0, 0}; Point(2) = {1, 0, 0}; Point(3) = {1, 0.1, 0}; Point(4) = {0, 0.1, 0};
    Line(1) = {1, 2}; Line(2) = {2, 3}; Line(3) = {3, 4}; Line(4) = {4, 1};
    Curve Loop(1) = {1, 2, 3, 4}; Plane Surface(1) = {1};
    a[] = Extrude {0, 0, 0.05} { Surface{1}; Layers{1}; Recombine; };
    Physical Surface("root") = {a[5]};
    """)

BAD = {
    # name: (geometry file text or None (absent), panel keys, key in message, fragment)
    "missing file": (None, 'geometry = "nowhere.geo"\nclamp = "root"\nthickness = 0.01',
                     "geometry", "not found"),
    "unreadable": ("Point(1) = {0, 0, 0;\nthis is no geometry\n",
                   'geometry = "g.geo"\nclamp = "root"\nthickness = 0.01', "geometry", "gmsh"),
    "no such group": (SURFACE, 'geometry = "g.geo"\nclamp = "rot"\nthickness = 0.01',
                      "clamp", "did you mean 'root'"),
    "empty clamp": (SURFACE, 'geometry = "g.geo"\nclamp = []\nthickness = 0.01', "clamp",
                    "empty"),
    "no volume": (NO_SURFACE, 'geometry = "g.geo"\nclamp = "root"\nthickness = 0.01',
                  "geometry", "no surface or volume"),
    "mixed cells": (MIXED, 'geometry = "g.geo"\nclamp = "root"\nmesh = {size = 0.05}',
                    "geometry", "mixed cell types"),
    "prisms": (PRISMS, 'geometry = "g.geo"\nclamp = "root"\nmesh = {size = 0.05}',
               "geometry", "prism"),
    "with length": (SURFACE, 'geometry = "g.geo"\nclamp = "root"\nthickness = 0.01\n'
                    'length = 1.0', "length", "not allowed"),
    "with width": (SURFACE, 'geometry = "g.geo"\nclamp = "root"\nthickness = 0.01\n'
                   'width = 0.1', "width", "not allowed"),
    "no thickness": (SURFACE, 'geometry = "g.geo"\nclamp = "root"', "thickness",
                     "needs thickness"),
    "too many cells": (SURFACE, 'geometry = "g.geo"\nclamp = "root"\nthickness = 0.01\n'
                       'mesh = {size = 1e-5}', "size", "limit 2000000"),
    "nx with geometry": (SURFACE, 'geometry = "g.geo"\nclamp = "root"\nthickness = 0.01\n'
                         'mesh = {nx = 4}', "nx", "not allowed"),
    "size with a box": (None, "length = 1.0\nwidth = 0.1\nthickness = 0.01\n"
                        "mesh = {size = 0.1}", "size", "not allowed"),
    "monitor outside": (SURFACE, 'geometry = "g.geo"\nclamp = "root"\nthickness = 0.01\n'
                        "monitors = {tip = [1.2, 0, 0]}", "monitors", "outside"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_drawing_exits_2_with_one_line_and_writes_nothing(case, tmp_path, cache_env):
    geometry, keys, key, fragment = BAD[case]
    if geometry is not None:
        (tmp_path / "g.geo").write_text(geometry)
    path = write_scene(tmp_path, textwrap.dedent("""\
        name = "bad"
        t_end = 0.1
        [materials.m]
        E = 7e10
        nu = 0.3
        rho = 2700.0
        [frames.hub]
        [panels.p]
        frame = "hub"
        material = "m"
        """) + keys + "\n")
    before = sorted(p.name for p in tmp_path.iterdir())
    mesh_dir = Path(cache_env["FLEXDYN_MESH_DIR"])
    meshes = sorted(mesh_dir.glob("*"))
    result = run_cli(["run", path, "--out", tmp_path / "out"], cache_env, cwd=tmp_path)
    assert result.returncode == 2, (result.returncode, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert "scene.toml" in lines[0] and key in lines[0], lines[0]
    assert fragment.lower() in lines[0].lower(), lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert sorted(mesh_dir.glob("*")) == meshes       # no mesh, no half-written file


# --- (e) the shipped drawings ---------------------------------------------------------------

def _blade_length(d):      # a tip corner to the root face's nearest edge
    return np.hypot(d["L"], d["S"] + d["C1"] / 2 - d["C0"] / 2)


def _wing_length(d):       # a tip corner to the root edge's nearest end
    return np.hypot(d["A"] + 3 * d["P"], d["W"] / 2 - d["R0"] / 2)


# name: (panel keys, its length scale from the drawn dimensions)
SHIPPED = {
    "plate_with_cutout.geo": ('clamp = "root"\nthickness = 0.005\nmesh = {size = 0.1}',
                              lambda d: d["L"]),
    "swept_blade.geo": ('clamp = "root"\nmesh = {size = 0.05}', _blade_length),
    "solar_wing.geo": ('clamp = "root"\nthickness = 0.02\nmesh = {size = 0.3}', _wing_length),
}


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_drawing_meshes_and_has_finite_modes(name, tmp_path):
    path = write_scene(tmp_path, textwrap.dedent(f"""\
        name = "shipped"
        t_end = 1.0
        [materials.al]
        E = 7e10
        nu = 0.3
        rho = 2700.0
        [frames.hub]
        [panels.p]
        frame = "hub"
        geometry = "{MESHES / name}"
        material = "al"
        """) + SHIPPED[name][0] + "\n")
    panel = load_scene(path).panels["p"]
    lam, _, _ = panel_modes(path, "p", 4)
    assert np.all(np.isfinite(lam)) and np.all(lam > 0)
    assert np.all(np.diff(lam) >= 0)
    # the length scale: the largest distance of a body point from the clamp
    assert panel.length == pytest.approx(SHIPPED[name][1](geo_parameters(MESHES / name)),
                                         rel=1e-9)


def test_coarse_curved_outline_is_split_into_quadrangles(tmp_path):
    """At size 0.2 the blossom recombination leaves triangles by the cutout of the shipped
    plate: the mesh is then made at twice the size and split into quadrangles (all
    hexahedra after the extrusion; finite modes)."""
    path = write_scene(tmp_path, textwrap.dedent(f"""\
        name = "coarse"
        t_end = 1.0
        [materials.al]
        E = 7e10
        nu = 0.3
        rho = 2700.0
        [frames.hub]
        [panels.p]
        frame = "hub"
        geometry = "{MESHES / 'plate_with_cutout.geo'}"
        clamp = "root"
        thickness = 0.005
        material = "al"
        mesh = {{size = 0.2}}
        """))
    lam = panel_modes(path, "p", 3)[0]
    assert np.all(np.isfinite(lam)) and np.all(lam > 0)


def test_write_scene_keeps_a_drawing_found_from_elsewhere(tmp_path):
    """A scene written with overrides into another directory (demos' coarse scenes, compare's
    runs) still finds its drawing, given relative to the original scene file."""
    from flexdyn.input.scene import load_scene, write_scene

    root = Path(__file__).resolve().parent.parent
    out = write_scene(root / "demos" / "solar_wing" / "scene.toml",
                      {"panels.wing.mesh.size": 0.5, "panels.wing.mesh.order": 2},
                      tmp_path / "elsewhere.toml")
    panel = load_scene(out).panels["wing"]
    assert panel.mesh.size == 0.5 and panel.length > 4.0
