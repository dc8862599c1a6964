"""Scene loader: a valid scene loads with the right values and defaults, and every kind of
bad input is one InputError naming the file, the key and the reason."""

from pathlib import Path

import numpy as np
import pytest

from flexdyn.input import reference, schema
from flexdyn.errors import InputError
from flexdyn.input.scene import frame_chain, load_scene

SPINUP_BEAM = """\
name = "spinup_beam"
t_end = 30.0
[materials.al]
E = 7e10
nu = 0.3
rho = 3000.0
[frames.hub]
parent = "ground"
hinge = {axis = [0, 0, 1], rate = "spinup(4, 15)"}
[panels.beam]
frame = "hub"
length = 10.0
width = 0.0775
thickness = 0.00516
material = "al"
mesh = {nx = 20, ny = 1, layers = 1, order = 2}
monitors = {tip = [10.0, 0.0, 0.0]}
"""


def write_scene(tmp_path: Path, text: str, name: str = "scene.toml") -> Path:
    """Write ``text`` to ``tmp_path/name`` and return the path."""
    path = tmp_path / name
    path.write_text(text)
    return path


def test_spinup_beam_loads_with_values_and_defaults(tmp_path):
    scene = load_scene(write_scene(tmp_path, SPINUP_BEAM))
    assert (scene.name, scene.t_end, scene.dt, scene.output_dt) == ("spinup_beam", 30.0, None, None)
    assert scene.rho_inf == 0.9 and scene.description == ""
    assert scene.path == tmp_path / "scene.toml"
    al = scene.materials["al"]
    assert (al.E, al.nu, al.rho) == (7e10, 0.3, 3000.0)
    hub = scene.frames["hub"]
    assert hub.parent == "ground" and hub.omega is None and hub.velocity is None
    np.testing.assert_array_equal(hub.origin, np.zeros(3))
    np.testing.assert_array_equal(hub.rotation, np.eye(3))
    assert hub.hinge.angle is None and hub.hinge.rate.text == "spinup(4, 15)"
    assert hub.hinge.rate.value(20.0) == 4.0
    beam = scene.panels["beam"]
    assert (beam.length, beam.width, beam.thickness) == (10.0, 0.0775, 0.00516)
    assert beam.material is al and beam.frame == "hub" and beam.n_modes == 10
    assert (beam.mesh.nx, beam.mesh.ny, beam.mesh.layers, beam.mesh.order) == (20, 1, 1, 2)
    np.testing.assert_array_equal(beam.monitors["tip"], [10.0, 0.0, 0.0])
    assert [f.name for f in frame_chain(scene, "hub")] == ["hub"]


def test_defaults_order_and_motion_forms(tmp_path):
    text = """\
name = "tree"
t_end = 1
dt = 0.01
output_dt = 0.1
rho_inf = 0.5
description = "two frames, child first"
[materials.m]
E = 1e9
nu = -0.2
rho = 1000
[frames.arm]
parent = "base"
origin = [1, 0, 0]
rotation = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
hinge = {axis = [0, 3, 4], angle = "0.1*sin(t)"}
[frames.base]
omega = [0, 0, "ramp(2, 0.5)"]
[frames.cart]
velocity = [1, 0, 0]
[panels.p]
frame = "arm"
length = 2
width = 1
thickness = 0.01
material = "m"
[panels.q]
frame = "cart"
length = 1
width = 1
thickness = 0.01
material = "m"
monitors = {corner = [1, 0.5, -0.005], root = [0, 0, 0]}
"""
    scene = load_scene(str(write_scene(tmp_path, text)))
    assert (scene.dt, scene.output_dt, scene.rho_inf) == (0.01, 0.1, 0.5)
    assert list(scene.frames) == ["base", "arm", "cart"]
    assert [f.name for f in frame_chain(scene, "arm")] == ["base", "arm"]
    arm = scene.frames["arm"]
    np.testing.assert_allclose(arm.hinge.axis, [0, 0.6, 0.8])
    assert arm.hinge.rate is None and arm.hinge.angle.text == "0.1*sin(t)"
    base, cart = scene.frames["base"], scene.frames["cart"]
    assert [w.value(1.0) for w in base.omega] == [0.0, 0.0, 2.0]
    assert all(v.is_identically_zero(0, 1) for v in base.velocity)
    assert all(w.is_identically_zero(0, 1) for w in cart.omega)
    assert cart.velocity[0].value(0.0) == 1.0
    p, q = scene.panels["p"], scene.panels["q"]
    assert (p.mesh.nx, p.mesh.ny, p.mesh.layers, p.mesh.order) == (8, 4, 1, 2)
    np.testing.assert_array_equal(p.monitors["tip"], [2.0, 0.0, 0.0])
    assert list(q.monitors) == ["corner", "root"]
    with pytest.raises(ValueError):
        p.origin[0] = 1.0  # arrays are read-only


def _replaced(old: str, new: str) -> str:
    assert old in SPINUP_BEAM, old
    return SPINUP_BEAM.replace(old, new)


EXTRA_FRAME = '[frames.arm]\nparent = "hub"\n'
BAD = {
    "toml syntax": (SPINUP_BEAM + "x = = 1\n", "", "TOML syntax error"),
    "typo in key": (_replaced("length =", "lenght ="), "panels.beam.lenght",
                    "did you mean 'length'"),
    "unknown top key": (SPINUP_BEAM.replace("t_end", "t_edn"), "t_edn", "did you mean 't_end'"),
    "unknown hinge key": (_replaced("rate =", "rat ="), "frames.hub.hinge.rat",
                          "did you mean 'rate'"),
    "missing material": (_replaced('material = "al"\n', ""), "panels.beam.material",
                         "missing required key"),
    "missing name": (_replaced('name = "spinup_beam"\n', ""), "name", "missing required key"),
    "missing panels": (SPINUP_BEAM.split("[panels.beam]")[0], "panels", "missing required key"),
    "empty panels": (SPINUP_BEAM.split("[panels.beam]")[0] + "[panels]\n", "panels",
                     "at least one panel"),
    "bool as number": (_replaced("E = 7e10", "E = true"), "materials.al.E", "got boolean true"),
    "string as number": (_replaced("length = 10.0", 'length = "10"'), "panels.beam.length",
                         "expected a number, got string"),
    "number as string": (_replaced('name = "spinup_beam"', "name = 3"), "name",
                         "expected a string"),
    "short vector": (_replaced('frame = "hub"', 'frame = "hub"\norigin = [0, 0]'),
                     "panels.beam.origin", "array of 3 numbers"),
    "vector of strings": (_replaced('frame = "hub"', 'frame = "hub"\norigin = [0, "a", 0]'),
                          "panels.beam.origin[1]", "expected a number"),
    "inf": (_replaced("E = 7e10", "E = inf"), "materials.al.E", "finite"),
    "nan": (_replaced("rho = 3000.0", "rho = nan"), "materials.al.rho", "finite"),
    "zero length": (_replaced("length = 10.0", "length = 0.0"), "panels.beam.length", "in (0, 10000]"),
    "negative width": (_replaced("width = 0.0775", "width = -1"), "panels.beam.width", "in (0, 10000]"),
    "zero thickness": (_replaced("thickness = 0.00516", "thickness = 0"),
                       "panels.beam.thickness", "in (0, 10000]"),
    "zero E": (_replaced("E = 7e10", "E = 0"), "materials.al.E", "in (0, 1e+18]"),
    "negative rho": (_replaced("rho = 3000.0", "rho = -1.0"), "materials.al.rho", "in (0, 1e+12]"),
    "zero t_end": (_replaced("t_end = 30.0", "t_end = 0"), "t_end", "> 0"),
    "negative dt": (_replaced("t_end = 30.0", "t_end = 30.0\ndt = -0.1"), "dt", "> 0"),
    "nu too large": (_replaced("nu = 0.3", "nu = 0.5"), "materials.al.nu", "(-1, 0.5)"),
    "nu too small": (_replaced("nu = 0.3", "nu = -1"), "materials.al.nu", "(-1, 0.5)"),
    "rho_inf": (_replaced("t_end = 30.0", "t_end = 30.0\nrho_inf = 1.5"), "rho_inf", "[0, 1]"),
    "unknown material": (_replaced('material = "al"', 'material = "alu"'),
                         "panels.beam.material", "did you mean 'al'"),
    "unknown frame": (_replaced('frame = "hub"', 'frame = "hbu"'), "panels.beam.frame",
                      "did you mean 'hub'"),
    "unknown parent": (_replaced('parent = "ground"', 'parent = "grund"'),
                       "frames.hub.parent", "did you mean 'ground'"),
    "cycle": (_replaced('parent = "ground"\nhinge = {axis = [0, 0, 1], rate = "spinup(4, 15)"}',
                        'parent = "arm"\n[frames.arm]\nparent = "hub"'),
              "frames.hub.parent", "cycle in the frame tree: hub -> arm -> hub"),
    "self parent": (_replaced('parent = "ground"', 'parent = "hub"'), "frames.hub.parent",
                    "hub -> hub"),
    "frame called ground": (SPINUP_BEAM + '[frames.ground]\n', "frames.ground",
                            "may not be called 'ground'"),
    "monitor outside": (_replaced("tip = [10.0, 0.0, 0.0]", "tip = [10.5, 0.0, 0.0]"),
                        "panels.beam.monitors.tip", "outside the panel"),
    "monitor off-centre": (_replaced("tip = [10.0, 0.0, 0.0]", "tip = [5, 0.05, 0.0]"),
                           "panels.beam.monitors.tip", "outside the panel"),
    "no monitors": (_replaced("monitors = {tip = [10.0, 0.0, 0.0]}", "monitors = {}"),
                    "panels.beam.monitors", "no monitors"),
    "zero axis": (_replaced("axis = [0, 0, 1]", "axis = [0, 0, 0]"), "frames.hub.hinge.axis",
                  "non-zero"),
    "non-orthonormal": (_replaced('frame = "hub"', 'frame = "hub"\n'
                                  'rotation = [[1, 0, 0], [0, 2, 0], [0, 0, 1]]'),
                        "panels.beam.rotation", "not a rotation"),
    "reflection": (_replaced('parent = "ground"', 'parent = "ground"\n'
                             'rotation = [[1, 0, 0], [0, 1, 0], [0, 0, -1]]'),
                   "frames.hub.rotation", "det = -1"),
    "bad rotation shape": (_replaced('parent = "ground"', 'parent = "ground"\n'
                                     'rotation = [[1, 0, 0], [0, 1]]'),
                           "frames.hub.rotation", "3x3"),
    "bad expression": (_replaced('"spinup(4, 15)"', '"foo(t)"'), "frames.hub.hinge.rate",
                       "unknown function 'foo'"),
    "malicious expression": (_replaced('"spinup(4, 15)"', '"__import__(\'os\').getcwd()"'),
                             "frames.hub.hinge.rate", "forbidden syntax"),
    "bad omega component": (_replaced('hinge = {axis = [0, 0, 1], rate = "spinup(4, 15)"}',
                                      'omega = [0, "t.x", 1]'),
                            "frames.hub.omega[1]", "attribute access"),
    "omega wrong length": (_replaced('hinge = {axis = [0, 0, 1], rate = "spinup(4, 15)"}',
                                     'omega = [0, 1]'), "frames.hub.omega",
                           "3 expressions, got array of length 2"),
    "expression of wrong type": (_replaced('rate = "spinup(4, 15)"', "rate = [1]"),
                                 "frames.hub.hinge.rate", "got array"),
    "rate and angle": (_replaced('rate = "spinup(4, 15)"', 'rate = 1, angle = "t"'),
                       "frames.hub.hinge", "exactly one of 'rate' and 'angle'"),
    "neither rate nor angle": (_replaced(', rate = "spinup(4, 15)"', ""),
                               "frames.hub.hinge", "exactly one of"),
    "hinge with omega": (_replaced('parent = "ground"', 'parent = "ground"\nomega = [0, 0, 1]'),
                         "frames.hub.hinge", "cannot be combined with 'omega'"),
    "omega on child": (SPINUP_BEAM + EXTRA_FRAME + "velocity = [1, 0, 0]\n",
                       "frames.arm.velocity", "only when parent = \"ground\""),
    "mesh too large": (_replaced("nx = 20, ny = 1", "nx = 2000, ny = 2000"),
                       "panels.beam.mesh", "mesh too large"),
    "order 5": (_replaced("order = 2", "order = 5"), "panels.beam.mesh.order", "one of 1, 2, 3, 4"),
    "geometry order 3": (_replaced("order = 2", "order = 2, geometry_order = 3"),
                         "panels.beam.mesh.geometry_order", "one of 1, 2"),
    "geometry above order": (_replaced("order = 2", "order = 1, geometry_order = 2"),
                             "panels.beam.mesh.geometry_order", "must not exceed"),
    "element": (_replaced("order = 2", 'order = 2, element = "shell"'),
                "panels.beam.mesh.element", "one of solid, sri"),
    "grading below 1": (_replaced("order = 2", "order = 2, grading = 0.5"),
                        "panels.beam.mesh.grading", "in [1, 1000]"),
    "nx zero": (_replaced("nx = 20", "nx = 0"), "panels.beam.mesh.nx", ">= 1"),
    "nx float": (_replaced("nx = 20", "nx = 2.5"), "panels.beam.mesh.nx", "expected an integer"),
    "n_modes zero": (_replaced('material = "al"', 'material = "al"\nn_modes = 0'),
                     "panels.beam.n_modes", "[1, 2000]"),
    "bad name": (_replaced("[panels.beam]", '[panels."bad name"]'), 'panels."bad name"',
                 "invalid name"),
    "material not a table": (_replaced("[materials.al]\nE = 7e10\nnu = 0.3\nrho = 3000.0",
                                       "[materials]\nal = 3"), "materials.al",
                             "expected a table, got integer"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_is_one_input_error(tmp_path, case):
    text, key, fragment = BAD[case]
    path = write_scene(tmp_path, text)
    with pytest.raises(InputError) as info:
        load_scene(path)
    message = str(info.value)
    assert info.value.where == (f"{path}: {key}" if key else str(path)), message
    assert fragment in info.value.reason, message
    assert "\n" not in message and info.value.exit_status == 2


def test_missing_directory_and_undecodable_files(tmp_path):
    for path, fragment in [(tmp_path / "nope.toml", "file not found"),
                           (tmp_path, "is a directory")]:
        with pytest.raises(InputError, match=fragment) as info:
            load_scene(path)
        assert info.value.where == str(path)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"name = '\xff\xfe'\n")
    with pytest.raises(InputError, match="UTF-8"):
        load_scene(binary)


def test_messages_stay_on_one_line_for_hostile_keys(tmp_path):
    path = write_scene(tmp_path, SPINUP_BEAM + '"multi\\nline" = 1\n')
    with pytest.raises(InputError) as info:
        load_scene(path)
    assert "\n" not in str(info.value) and "unknown key" in str(info.value)


def test_reference_lists_every_key():
    text = reference.reference_markdown()
    for table in (schema.SCENE, schema.MATERIAL, schema.FRAME, schema.HINGE, schema.PANEL,
                  schema.MESH):
        assert f"### `{table.title}`" in text
        for key in table.keys:
            assert f"| `{key.name}` |" in text


# --- overrides (the demos' coarse scenes) ----------------------------------------------


def test_overrides_replace_keys_before_validation(tmp_path):
    from flexdyn.input.scene import write_scene as write_merged

    path = write_scene(tmp_path, SPINUP_BEAM)
    scene = load_scene(path, {"panels.beam.mesh.nx": 8, "t_end": 12,
                              "panels": {"beam": {"n_modes": 3, "mesh": {"layers": 2}}}})
    assert scene.t_end == 12.0 and scene.panels["beam"].n_modes == 3
    assert (scene.panels["beam"].mesh.nx, scene.panels["beam"].mesh.layers) == (8, 2)
    assert scene.panels["beam"].mesh.ny == 1 and scene.panels["beam"].length == 10.0
    assert load_scene(path).panels["beam"].mesh.nx == 20      # the file is untouched
    merged = load_scene(write_merged(path, {"panels.beam.mesh.nx": 8, "t_end": 12},
                                     tmp_path / "coarse.toml"))
    assert merged.t_end == 12.0 and merged.panels["beam"].mesh.nx == 8
    assert merged.frames["hub"].hinge.rate.text == scene.frames["hub"].hinge.rate.text


@pytest.mark.parametrize("overrides, key, reason", [
    ({"panels.beam.mesh.nxx": 8}, "panels.beam.mesh.nxx", "did you mean 'nx'"),
    ({"tend": 3}, "tend", "unknown key 'tend'"),
    ({"panels.plate9.n_modes": 3}, "panels.plate9", "no [panels.plate9]"),
    ({"t_end.x": 1}, "t_end", "has no sub-keys"),
    ({"panels": {"beam": {"mesh": {"nx": 0}}}}, "panels.beam.mesh.nx", ">= 1"),
])
def test_bad_override_is_input_error_naming_the_key(tmp_path, overrides, key, reason):
    path = write_scene(tmp_path, SPINUP_BEAM)
    with pytest.raises(InputError) as err:
        load_scene(path, overrides)
    assert err.value.where == f"{path} (overrides): {key}"
    assert reason in err.value.reason
