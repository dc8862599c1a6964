"""Applied loads on a drawing's own physical groups (issue 19, part 3): tractions and
pressures `on` named curve groups of a surface drawing (their extruded faces) and face
groups of a solid one, in every model.

- Rigid limit: on the shipped plate with a cutout (a traction on the hole's cylindrical
  face, a pressure on the tip face and on the top) and the shipped swept blade (a traction
  on its tip face), the clamp force and moment of a `kg` run are the loads' resultant,
  traction x area at the face's centroid, computed here from the drawn dimensions
  (measured within 2e-5 and 1e-5 of the largest component; the test allows 2e-4).
- Small deflection: a strip drawn in two halves, a shear traction on one long side and a
  pull on the tip, ramped and held: `kg` and `nl` agree with `full` (`linear` misses the
  pull's geometric stiffness, as it should).
- Bad `on`: the clamp, a group sharing the clamp's curves, a line inside the body, a group
  of the wrong dimension, a name clash with `top`, an unknown name: exit 2, one line.
"""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from conftest import ROOT, geo_parameters, run_cli, write_scene
from flexdyn import models
from flexdyn.errors import InputError
from flexdyn.input.scene import load_scene
from flexdyn.models.driver import RunOptions

MESHES = ROOT / "meshes"
AXES = ("F1", "F2", "F3", "M1", "M2", "M3")


def scene(panel: str, t_end: float, dt: float, E: float = 7e10, n_modes: int = 4) -> str:
    return textwrap.dedent(f"""\
        name = "drawn_loads"
        t_end = {t_end}
        dt = {dt}
        [materials.m]
        E = {E}
        nu = 0.3
        rho = 2700.0
        [frames.hub]
        [panels.p]
        frame = "hub"
        material = "m"
        n_modes = {n_modes}
        """) + textwrap.dedent(panel)


def final(result) -> dict:
    """The last row of a run's history by column name."""
    assert result.status == 0, result.summary["reason"]
    cols = list(result.columns)
    cols = ["t"] * (len(cols) < result.history.shape[1]) + cols
    return dict(zip(cols, result.history[-1]))


def clamp_loads(tmp_path, text: str) -> np.ndarray:
    result = models.run(load_scene(write_scene(tmp_path, text)),
                        RunOptions(model="kg", out=tmp_path / "kg", plots=False, quiet=True))
    row = final(result)
    return np.array([row[f"p.clamp.{c}"] for c in AXES])


def resultant(forces_at: list) -> np.ndarray:
    """(F, M about the origin) of forces F at points c: [(F, c), ...]."""
    F = sum(np.asarray(f, float) for f, _ in forces_at)
    M = sum(np.cross(c, f) for f, c in forces_at)
    return np.concatenate([F, M])


RAMP = 'ramp(1, 0.05)'        # stiff panels, heavy damping: at rest long before t_end


def test_plate_with_cutout_group_loads_give_their_resultant(tmp_path):
    """A traction on `hole` (the cutout's face, 2 pi R t), a pressure on `tip` (W t) and on
    `top` (the rectangle minus the disc): the clamp loads of their resultant."""
    d = geo_parameters(MESHES / "plate_with_cutout.geo")
    L, W, R, XC, YC, t = d["L"], d["W"], d["R"], d["XC"], d["YC"], 0.005
    tr, p_tip, p_top = np.array([300.0, -200.0, 500.0]), 4000.0, 20.0
    got = clamp_loads(tmp_path, scene(f"""\
        geometry = "{MESHES / 'plate_with_cutout.geo'}"
        clamp = "root"
        thickness = {t}
        mesh = {{size = 0.1}}
        damping = {{alpha = 3000.0}}
        [panels.p.applied.rim]
        on = "hole"
        traction = ["{tr[0]}*{RAMP}", "{tr[1]}*{RAMP}", "{tr[2]}*{RAMP}"]
        [panels.p.applied.push]
        on = "tip"
        pressure = "{p_tip}*{RAMP}"
        [panels.p.applied.wind]
        on = "top"
        pressure = "{p_top}*{RAMP}"
        """, t_end=0.2, dt=0.002, E=1e15))
    top = L * W - np.pi * R ** 2
    x_top = (L * W * L / 2 - np.pi * R ** 2 * XC) / top
    expected = resultant([(tr * 2 * np.pi * R * t, [XC, YC, 0.0]),
                          ([-p_tip * W * t, 0, 0], [L, 0, 0]),
                          ([0, 0, -p_top * top], [x_top, 0, t / 2])])
    assert np.allclose(got[:3], expected[:3], rtol=0, atol=2e-4 * np.abs(expected[:3]).max())
    assert np.allclose(got[3:], expected[3:], rtol=0, atol=2e-4 * np.abs(expected[3:]).max())


def test_swept_blade_tip_traction_gives_its_resultant(tmp_path):
    """A solid drawing: a traction on the blade's `tip` face (C1 x T1 at (L, S, 0))."""
    d = geo_parameters(MESHES / "swept_blade.geo")
    tr = np.array([1000.0, 2000.0, -3000.0])
    got = clamp_loads(tmp_path, scene(f"""\
        geometry = "{MESHES / 'swept_blade.geo'}"
        clamp = "root"
        mesh = {{size = 0.08}}
        damping = {{alpha = 3000.0}}
        [panels.p.applied.shear]
        on = "tip"
        traction = ["{tr[0]}*{RAMP}", "{tr[1]}*{RAMP}", "{tr[2]}*{RAMP}"]
        """, t_end=0.2, dt=0.002, E=1e15))
    expected = resultant([(tr * d["C1"] * d["T1"], [d["L"], d["S"], 0.0])])
    assert np.allclose(got, expected, rtol=0, atol=2e-4 * np.abs(expected).max())


# a 1 x 0.1 m strip drawn as two transfinite halves joined along x1 = 0.5 ("seam")
STRIP = textwrap.dedent("""\
    Point(1) = {0, -0.05, 0}; Point(2) = {0.5, -0.05, 0}; Point(3) = {1, -0.05, 0};
    Point(4) = {1, 0.05, 0}; Point(5) = {0.5, 0.05, 0}; Point(6) = {0, 0.05, 0};
    Point(7) = {0.5, 0.0, 0};
    Line(1) = {1, 2}; Line(2) = {2, 3}; Line(3) = {3, 4}; Line(4) = {4, 5};
    Line(5) = {5, 6}; Line(6) = {6, 1}; Line(7) = {2, 5};
    Curve Loop(1) = {1, 7, 5, 6}; Plane Surface(1) = {1};
    Curve Loop(2) = {2, 3, 4, -7}; Plane Surface(2) = {2};
    Transfinite Curve{1, 2, 4, 5} = 6; Transfinite Curve{3, 6, 7} = 3;
    Transfinite Surface{1, 2}; Recombine Surface{1, 2};
    Physical Curve("root") = {6};
    Physical Curve("tip") = {3};
    Physical Curve("side") = {4, 5};
    Physical Curve("seam") = {7};
    Physical Curve("edge") = {6, 1};
    Physical Surface("halves") = {1, 2};
    Physical Point("corner") = {7};
    """)


def strip_scene(tmp_path, applied: str, geo: str = STRIP, **kw) -> str:
    (tmp_path / "strip.geo").write_text(geo)
    return scene("""\
        geometry = "strip.geo"
        clamp = "root"
        thickness = 0.01
        monitors = {near = [1.0, -0.05, 0.0], far = [1.0, 0.05, 0.0]}
        """ + applied, **kw)


def test_group_loads_in_every_model_agree_with_full(tmp_path):
    """Small deflection (a tenth of the thickness): a shear traction on the long side
    `side` (x2 = +w/2) and a pull on `tip` (a suction of 1e5 Pa: 100 N, 7 % of the strip's
    buckling load), ramped over 10 first periods at zeta_1 = 0.2 and held. The tip
    corners' u3 of `kg` (the pull's K_G in it) and `nl` (the loads' static corrections in
    its basis) within 1 % of `full`'s (measured 0.7 % and 0.02 %); `linear`, which has no
    K_G of the pull, 6-7 % over (the test asks 3 to 10 %); `nl`'s axial u1 (the pull's stretch less
    the bending's shortening) within 2 % (measured 0.9 %). 4 modes."""
    w1 = 3.516 * np.sqrt(7e10 * 0.01 ** 2 / 12 / 2700.0)
    ramp = 10 * 2 * np.pi / w1
    text = strip_scene(tmp_path, f"""\
        damping = {{alpha = {0.4 * w1}}}
        [panels.p.applied.shear]
        on = "side"
        traction = [0, 0, "ramp(500, {ramp})"]
        [panels.p.applied.pull]
        on = "tip"
        pressure = "ramp(-1e5, {ramp})"
        """, t_end=ramp + 0.5, dt=0.01)
    sc = load_scene(write_scene(tmp_path, text))
    rows = {m: final(models.run(sc, RunOptions(model=m, out=tmp_path / m, plots=False,
                                               quiet=True)))
            for m in ("full", "linear", "kg", "nl")}
    for point in ("near", "far"):
        ref = rows["full"][f"p.{point}.u3"]
        assert 9e-4 < ref < 1.1e-3
        for m in ("kg", "nl"):
            assert rows[m][f"p.{point}.u3"] == pytest.approx(ref, rel=1e-2), (m, point)
        assert 1.03 < rows["linear"][f"p.{point}.u3"] / ref < 1.1, point
        assert rows["nl"][f"p.{point}.u1"] == pytest.approx(rows["full"][f"p.{point}.u1"],
                                                            rel=2e-2), point


BAD_ON = [
    ("root", "the clamp's"),
    ("edge", "the clamp's"),
    ("seam", "not on the boundary"),
    ("halves", "holds surfaces, not curves"),
    ("corner", "holds points"),
    ("tipp", "did you mean 'tip'"),
]


@pytest.mark.parametrize("on, reason", BAD_ON)
def test_bad_group_for_a_load(tmp_path, on, reason):
    text = strip_scene(tmp_path, f'applied = {{f = {{on = "{on}", pressure = "1"}}}}\n',
                       t_end=0.1, dt=0.01)
    with pytest.raises(InputError) as err:
        load_scene(write_scene(tmp_path, text))
    assert "applied.f.on" in err.value.where and reason in err.value.reason, str(err.value)


def test_group_named_top_clashes_and_exits_2(tmp_path, cache_env):
    """A curve group named `top` on a surface drawing: which faces are meant is ambiguous
    (the extruded face x3 = +t/2 has that name): exit 2, one line naming the key."""
    path = write_scene(tmp_path, strip_scene(tmp_path, 'applied = {f = {on = "top", '
                                             'pressure = "1"}}\n', t_end=0.1, dt=0.01,
                                             geo=STRIP.replace('"side"', '"top"')))
    proc = run_cli(["modes", path], cache_env, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "applied.f.on" in lines[0] and "rename it" in lines[0], lines
    assert str(path) in lines[0]
