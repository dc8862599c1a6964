"""Drawings given as mesh files, STEP and BREP (issue 19): a .msh written here with gmsh's
API against the built-in box of the same cells, the same .msh with an inverted, a
degenerate or a folded cell (exit 2, one line, nothing written); a strip drawn with
OpenCASCADE and written as .brep, a bar written as .step in millimetres, their groups named
in a .geo that merges them, against the built-in box (the same structured mesh: the same
frequencies to round-off; the STEP read in metres); a STEP or BREP without groups, a gmsh
failure while the mesh is written (no file left in meshes/), and the other bad drawn input
the issue lists (several volume groups, a solid's size, a point in a drawing's hole)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, run_cli, write_scene
from flexdyn.input.scene import load_scene

# a 2 x 1 x 1 bar of two unit hexahedra, gmsh's node order (bottom face counter-clockwise
# seen from +x3, then the top face), in the box's coordinates 0 <= x1 <= 2, |x2|, |x3| <= 1/2
BAR_X = np.array([[x, y, z] for z in (-0.5, 0.5) for y in (-0.5, 0.5) for x in (0.0, 1.0, 2.0)])
BAR_HEXES = [[0, 1, 4, 3, 6, 7, 10, 9], [1, 2, 5, 4, 7, 8, 11, 10]]
BAR_ROOT = [0, 3, 9, 6]                  # the face x1 = 0 (outward normal -x1)


def gmsh_mesh_file(path: Path, x, cells, cell_type, root, root_type, dim: int) -> None:
    """A .msh of one discrete entity of dimension ``dim`` holding ``cells`` (node indices
    from 0) in the physical group "body", its boundary entity the clamp ``root`` in the
    group "root"."""
    import gmsh

    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    try:
        gmsh.model.add("msh")
        gmsh.model.addDiscreteEntity(dim - 1, 1)
        gmsh.model.addDiscreteEntity(dim, 1, [1])
        gmsh.model.mesh.addNodes(dim, 1, np.arange(1, len(x) + 1), np.ravel(x))
        gmsh.model.mesh.addElements(dim, 1, [cell_type], [np.arange(1, len(cells) + 1)],
                                    [np.ravel(cells) + 1])
        gmsh.model.mesh.addElements(dim - 1, 1, [root_type], [[len(cells) + 1]],
                                    [np.ravel(root) + 1])
        for d, name in ((dim, "body"), (dim - 1, "root")):
            gmsh.model.setPhysicalName(d, gmsh.model.addPhysicalGroup(d, [1]), name)
        gmsh.write(str(path))
    finally:
        gmsh.finalize()


SCENE = """\
    name = "drawn_files"
    t_end = 0.02
    dt = 0.01
    [materials.m]
    E = 7e10
    nu = 0.3
    rho = 2700.0
    [frames.hub]
    [panels.p]
    frame = "hub"
    material = "m"
    n_modes = 4
    """


def scene(tmp_path, keys: str, name="scene.toml") -> Path:
    return write_scene(tmp_path, textwrap.dedent(SCENE) + textwrap.dedent(keys), name)


def frequencies(path, n=4) -> np.ndarray:
    from flexdyn.fem.modes import build_panel_model, solve_modes

    model = build_panel_model(load_scene(path).panels["p"], solver="direct")
    return np.sqrt(solve_modes(model, n).eigenvalues)


def exits_2_writing_nothing(path, cache_env, key: str, fragment: str,
                            meshed: bool = False) -> str:
    """Run the scene: exit 2, one line naming the scene file, ``key`` and ``fragment``; no
    run directory and no mesh file written (``meshed``: a fault found on the mesh, which is
    right and stays in the cache, whole: the panel's own mesh file and nothing else)."""
    mesh_dir = Path(cache_env["FLEXDYN_MESH_DIR"])
    mesh_dir.mkdir(parents=True, exist_ok=True)
    before, meshes = sorted(path.parent.iterdir()), sorted(mesh_dir.iterdir())
    r = run_cli(["run", path, "--model", "kg", "--out", path.parent / "out"], cache_env,
                cwd=path.parent)
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert str(path) in lines[0] and key in lines[0], lines[0]
    assert fragment in lines[0], lines[0]
    assert sorted(path.parent.iterdir()) == before
    new = sorted(set(mesh_dir.iterdir()) - set(meshes))
    if meshed:
        from flexdyn.fem.mesh import mesh_path

        mesh = mesh_path(load_scene(path).panels["p"], mesh_dir)
        assert mesh.exists()
        new = [p for p in new if p != mesh]
    assert new == []
    return lines[0]


# --- a mesh file: the built-in box's cells, and cells DOLFINx must not be given -------------

MSH_KEYS = """\
    geometry = "bar.msh"
    clamp = "root"
    mesh = {order = 2, geometry_order = 1, element = "solid"}
    """
BOX_KEYS = """\
    length = 2.0
    width = 1.0
    thickness = 1.0
    mesh = {nx = 2, ny = 1, layers = 1, order = 2, geometry_order = 1, element = "solid"}
    """


def test_mesh_file_is_the_box_of_the_same_cells(tmp_path):
    """The two hexahedra written as a .msh (meshed as given) and the built-in 2 x 1 x 1
    box: the same cells, so the same frequencies to round-off; the length scale 2 m."""
    gmsh_mesh_file(tmp_path / "bar.msh", BAR_X, BAR_HEXES, 5, BAR_ROOT, 3, 3)
    drawn = scene(tmp_path, MSH_KEYS)
    box = scene(tmp_path, BOX_KEYS, "box.toml")
    assert load_scene(drawn).panels["p"].length == pytest.approx(2.0, rel=1e-12)
    np.testing.assert_allclose(frequencies(drawn), frequencies(box), rtol=1e-9)


@pytest.mark.parametrize("case, fragment", [("inverted", "1 of 2 cells are inverted"),
                                            ("flat", "1 of 2 cells are degenerate (zero volume"),
                                            ("tangled", "1 of 2 cells are inverted")])
def test_mesh_file_with_a_bad_cell_exits_2(tmp_path, cache_env, case, fragment):
    """The bar's second hexahedron inverted (its top and bottom faces swapped), flat (its
    top face on its bottom one) or tangled (a top corner pushed below the cell)."""
    x, cells = BAR_X.copy(), [list(c) for c in BAR_HEXES]
    if case == "inverted":
        cells[1] = cells[1][4:] + cells[1][:4]
    elif case == "flat":
        cells[1] = cells[1][:4] * 2
    else:
        x = np.vstack([x, [1.5, 0.0, -1.0]])
        cells[1][6] = len(x) - 1
    gmsh_mesh_file(tmp_path / "bar.msh", x, cells, 5, BAR_ROOT, 3, 3)
    line = exits_2_writing_nothing(scene(tmp_path, MSH_KEYS), cache_env, "geometry", fragment)
    assert "bar.msh" in line and "the first, element " in line
    if case != "tangled":         # where to find it: the cell's centre
        assert f"at (1.5, 0, {-0.5 if case == 'flat' else 0})" in line, line


def test_surface_mesh_file_with_a_folded_quadrangle_exits_2(tmp_path, cache_env):
    """A surface .msh (extruded by flexdyn) of two quadrangles, the second's corners in a
    bow tie: its Jacobian changes sign inside."""
    x = np.array([[0, -0.05, 0], [0.5, -0.05, 0], [1, -0.05, 0],
                  [0, 0.05, 0], [0.5, 0.05, 0], [1, 0.05, 0]], float)
    quads = [[0, 1, 4, 3], [1, 2, 4, 5]]
    gmsh_mesh_file(tmp_path / "strip.msh", x, quads, 3, [3, 0], 1, 2)
    path = scene(tmp_path, 'geometry = "strip.msh"\nclamp = "root"\nthickness = 0.01\n')
    exits_2_writing_nothing(path, cache_env, "geometry", "1 of 2 cells are folded")


# --- STEP and BREP, drawn with OpenCASCADE here --------------------------------------------

def write_occ(path: Path, draw) -> None:
    """``draw(gmsh.model.occ)`` written to ``path`` (gmsh writes STEP in millimetres)."""
    import gmsh

    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    try:
        gmsh.model.add("occ")
        draw(gmsh.model.occ)
        gmsh.model.occ.synchronize()
        gmsh.write(str(path))
    finally:
        gmsh.finalize()


def structured_geo(cad: Path, counts: tuple) -> str:
    """A .geo merging ``cad`` (read in metres) and meshing it as the built-in box meshes
    itself: counts[i] elements on its curves along x_i, transfinite recombined surfaces
    (and volume), the physical group "root" the entities at x1 = 0 one dimension below
    the drawing's (curves of a surface, faces of a solid)."""
    import gmsh

    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.option.setString("Geometry.OCCTargetUnit", "M")
    try:
        gmsh.open(str(cad))
        dim = max(d for d, _ in gmsh.model.getEntities())
        boxes = {(d, t): np.array(gmsh.model.getBoundingBox(d, t))
                 for d, t in gmsh.model.getEntities()}
    finally:
        gmsh.finalize()
    along = {i: [t for (d, t), b in boxes.items() if d == 1
                 and int(np.argmax(b[3:] - b[:3])) == i] for i in range(3)}
    root = [t for (d, t), b in boxes.items() if d == dim - 1 and b[3] < 1e-6]
    surfaces = [t for d, t in boxes if d == 2]
    tags = lambda ts: ", ".join(map(str, ts))
    lines = ['SetFactory("OpenCASCADE");', f'Merge "{cad.name}";']
    lines += [f"Transfinite Curve{{{tags(along[i])}}} = {counts[i] + 1};"
              for i in range(dim)]
    lines += [f"Transfinite Surface{{{tags(surfaces)}}};", f"Recombine Surface{{{tags(surfaces)}}};"]
    if dim == 3:
        lines += ["Transfinite Volume{1};"]
    lines += [f'Physical {"Surface" if dim == 3 else "Curve"}("root") = {{{tags(root)}}};']
    return "\n".join(lines) + "\n"


def test_brep_strip_is_the_box(tmp_path):
    """A 1 x 0.1 m rectangle drawn with OpenCASCADE, written as .brep, its clamp named in a
    .geo that merges it, extruded to 10 mm: the built-in 10 x 2 x 1 box's cells, so its
    frequencies to round-off (1e-9). The .geo's cache key follows the .brep's content."""
    from flexdyn.input.drawing_file import file_digest
    from flexdyn.fem.mesh import mesh_key

    write_occ(tmp_path / "strip.brep", lambda occ: occ.addRectangle(0, -0.05, 0, 1.0, 0.1))
    (tmp_path / "strip.geo").write_text(structured_geo(tmp_path / "strip.brep", (10, 2)))
    keys = 'clamp = "root"\nthickness = 0.01\nmesh = {order = 2, element = "sri"}\n'
    drawn = scene(tmp_path, 'geometry = "strip.geo"\n' + keys)
    box = scene(tmp_path, BOX_KEYS.replace("2.0", "1.0").replace("1.0\n    thickness = 1.0",
                                                                 "0.1\n    thickness = 0.01")
                .replace("nx = 2", "nx = 10").replace("ny = 1", "ny = 2")
                .replace("geometry_order = 1, element = \"solid\"", "element = \"sri\""),
                "box.toml")
    assert load_scene(box).panels["p"].width == 0.1
    panel = load_scene(drawn).panels["p"]
    assert panel.length == pytest.approx(1.0, rel=1e-12) and panel.geometry.kind == "surface"
    np.testing.assert_allclose(frequencies(drawn), frequencies(box), rtol=1e-9)
    digest, key = file_digest(tmp_path / "strip.geo"), mesh_key(panel)
    write_occ(tmp_path / "strip.brep", lambda occ: occ.addRectangle(0, -0.05, 0, 1.1, 0.1))
    assert file_digest(tmp_path / "strip.geo") != digest
    assert mesh_key(load_scene(drawn).panels["p"]) != key


def test_step_bar_in_millimetres_is_the_box_in_metres(tmp_path):
    """A 1000 x 100 x 20 mm solid bar drawn with OpenCASCADE, written as .step (gmsh writes
    millimetres, the file says so), its clamp face named in a .geo that merges it: read in
    metres, a 1 m panel whose 10 x 2 x 1 hexahedra are the built-in box's, so its
    frequencies to round-off (1e-9); read in millimetres they would be 1e-3 of them."""
    write_occ(tmp_path / "bar.step", lambda occ: occ.addBox(0, -50, -10, 1000, 100, 20))
    assert "SI_UNIT(.MILLI.,.METRE.)" in (tmp_path / "bar.step").read_text()
    (tmp_path / "bar.geo").write_text(structured_geo(tmp_path / "bar.step", (10, 2, 1)))
    element = 'mesh = {order = 2, geometry_order = 2, element = "solid"}\n'
    drawn = scene(tmp_path, 'geometry = "bar.geo"\nclamp = "root"\n' + element)
    box = scene(tmp_path, "length = 1.0\nwidth = 0.1\nthickness = 0.02\nmesh = {nx = 10, "
                'ny = 2, layers = 1, order = 2, geometry_order = 2, element = "solid"}\n',
                "box.toml")
    panel = load_scene(drawn).panels["p"]
    assert panel.geometry.kind == "solid"
    assert panel.length == pytest.approx(1.0, rel=1e-9)
    assert panel.thickness == pytest.approx(0.02, rel=1e-9)
    np.testing.assert_allclose(frequencies(drawn), frequencies(box), rtol=1e-9)


@pytest.mark.parametrize("name", ["bar.step", "bar.brep"])
def test_step_or_brep_without_groups_exits_2_saying_how(tmp_path, cache_env, name):
    write_occ(tmp_path / name, lambda occ: occ.addBox(0, -0.05, -0.01, 1.0, 0.1, 0.02))
    path = scene(tmp_path, f'geometry = "{name}"\nclamp = "root"\n')
    line = exits_2_writing_nothing(path, cache_env, "clamp", "holds no physical groups")
    assert f'Merge "{name}"' in line and 'Physical Surface("root")' in line
    assert "it has 6 surfaces" in line


# --- a gmsh failure while the mesh is written leaves nothing in meshes/ ---------------------

def test_gmsh_failure_while_writing_leaves_no_mesh(tmp_path, monkeypatch):
    """gmsh failing to mesh (an InputError naming the scene file and `geometry`) or dying
    half-way through writing the file: the mesh directory is left as it was (the file is
    written under a temporary name and renamed only when whole)."""
    import gmsh

    from flexdyn.errors import InputError
    from flexdyn.fem.mesh import mesh_path, write_mesh

    path = scene(tmp_path, f'geometry = "{ROOT / "meshes" / "plate_with_cutout.geo"}"\n'
                 'clamp = "root"\nthickness = 0.01\nmesh = {size = 0.2}\n')
    panel = load_scene(path).panels["p"]
    out = tmp_path / "meshes"
    out.mkdir()

    def fail(*args, **kw):
        raise Exception("Mesh generation error (simulated)")

    with monkeypatch.context() as m:
        m.setattr(gmsh.model.mesh, "generate", fail)
        with pytest.raises(InputError) as err:
            write_mesh(panel, out)
    assert err.value.where.endswith("panels.p.geometry") and str(path) in err.value.where
    assert "gmsh failed to mesh it: Mesh generation error" in err.value.reason
    assert list(out.iterdir()) == []
    real_write = gmsh.write

    def half_write(name):
        real_write(name)
        Path(name).write_bytes(Path(name).read_bytes()[:1000])
        raise Exception("Disk full (simulated)")

    with monkeypatch.context() as m:
        m.setattr(gmsh, "write", half_write)
        with pytest.raises(Exception, match="Disk full"):
            write_mesh(panel, out)
    assert list(out.iterdir()) == []
    written = write_mesh(panel, out)                 # and then a whole one
    assert written == mesh_path(panel, out) and list(out.iterdir()) == [written]


# --- more bad drawings: exit 2, one line, nothing written ------------------------------------

TWO_GROUPS = """\
    SetFactory("OpenCASCADE");
    Box(1) = {0, -0.05, -0.01, 1, 0.1, 0.02};
    Physical Volume("spar") = {1};
    Physical Volume("skin") = {1};
    Physical Surface("root") = {1};
    """
PLATE = ROOT / "meshes" / "plate_with_cutout.geo"
HOLE = "[0.6, 0.0, 0.0]"            # the centre of the plate's cutout (XC, YC; R = 0.15)
BAD = {
    # name: (geometry file text or None, panel keys, key in the message, fragment[, found
    # on the mesh: a point force or mass off the body, which the mesh's cells decide])
    "overlapping volume groups": (TWO_GROUPS, 'geometry = "g.geo"\nclamp = "root"',
                                  "body", 'name the panel\'s with body = "..."'),
    "a solid's size": (None, f'geometry = "{ROOT / "meshes" / "swept_blade.geo"}"\n'
                       'clamp = "root"\nmesh = {size = 0.001}', "mesh.size",
                       "limit 2000000"),
    "force in the hole": (None, f'geometry = "{PLATE}"\nclamp = "root"\nthickness = 0.01\n'
                          'mesh = {size = 0.2}\n'
                          f'applied = {{f = {{at = {HOLE}, force = [0, 0, 1], radius = 0.05}}}}',
                          "applied.f.at", "outside the body", True),
    "mass in the hole": (None, f'geometry = "{PLATE}"\nclamp = "root"\nthickness = 0.01\n'
                         'mesh = {size = 0.2}\n'
                         f'masses = {{m = {{at = {HOLE}, mass = 1.0, radius = 0.1}}}}',
                         "masses.m.radius", "no body within radius 0.1", True),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_drawn_input_exits_2(tmp_path, cache_env, case):
    text, keys, key, fragment, *meshed = BAD[case]
    if text is not None:
        (tmp_path / "g.geo").write_text(textwrap.dedent(text))
    exits_2_writing_nothing(scene(tmp_path, keys + "\n"), cache_env, key, fragment, *meshed)
