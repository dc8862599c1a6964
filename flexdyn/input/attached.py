"""What a panel carries (issue 19): point masses (``masses``) and applied loads (``applied``),
read from a panel's table into plain data objects (FORMULATION.md section 12).

A point mass is a rigid body (mass, inertia about its point) bonded to the cells of the
body within ``radius`` of its point; a point force is spread the same way; tractions and
pressures act on a facet group (a box's faces by name, a drawing's physical groups). Every
applied load is dead: its direction is fixed in the panel's axes (a pressure acts along the
undeformed face's normal), its magnitude a given function of time
(:mod:`flexdyn.input.expr`). Where a check needs the mesh (a point of a drawn panel in its
body, cells within a radius), it is made when the panel's model is built
(:mod:`flexdyn.fem.attachments`), with the same one-line error naming the scene file's key.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexdyn.input.expr import Expr
from flexdyn.input.loc import _did_you_mean

# facet groups of a box by name (a drawing's are its physical groups: ``drawing.face_groups``);
# the clamp's names are refused for loads unless a drawing has a loadable group of the name
BOX_FACES = ("tip", "top", "bottom", "side_neg", "side_pos")
CLAMP_NAMES = ("clamp", "root")


@dataclass(frozen=True, eq=False)
class PointMass:
    """A rigid body of ``mass`` (kg) and ``inertia`` (kg m^2, about ``at``, panel axes) whose
    point ``at`` (panel coordinates, m; may lie outside the body) moves with the mean
    affine motion of the body's cells within ``radius`` of it. ``where`` names its key."""

    name: str
    at: np.ndarray
    mass: float
    inertia: np.ndarray
    radius: float
    where: str


@dataclass(frozen=True, eq=False)
class PointLoad:
    """A dead point force (N, panel axes) at the body point ``at``, components functions of
    t, spread over the cells within ``radius`` like a point mass."""

    name: str
    at: np.ndarray
    force: tuple[Expr, Expr, Expr]
    radius: float
    where: str


@dataclass(frozen=True, eq=False)
class FaceLoad:
    """A dead load on the facet group ``on``: a traction (N/m^2, panel axes, components
    functions of t) or a pressure p(t) (N/m^2) along minus the undeformed outward normal.
    ``tags``: on a drawing, the mesh's facet tags of the group (``drawing.face_groups``);
    None on a box, whose faces are found by name."""

    name: str
    on: str
    traction: tuple[Expr, Expr, Expr] | None
    pressure: Expr | None
    where: str
    tags: tuple | None = None


# the facet groups a load may name on a box, as ``read_applied`` takes them (found by name:
# no mesh tags); a drawing's come from the drawing (``drawing.face_groups``)
BOX_FACE_GROUPS = {name: None for name in BOX_FACES}


def time_functions(load) -> list[Expr]:
    """The expressions of a load's components (3 for a force or traction, 1 for a pressure)."""
    if isinstance(load, FaceLoad) and load.pressure is not None:
        return [load.pressure]
    return list(load.force if isinstance(load, PointLoad) else load.traction)


# --- reading a panel's keys -------------------------------------------------------------


def box_distance(point: np.ndarray, length: float, width: float, thickness: float) -> float:
    """Distance from ``point`` to the box 0 <= x1 <= length, |x2| <= width/2, |x3| <= t/2."""
    lower = np.array([0.0, -width / 2, -thickness / 2])
    upper = np.array([length, width / 2, thickness / 2])
    return float(np.linalg.norm(np.maximum(0.0, np.maximum(lower - point, point - upper))))


def read_masses(values: dict, box: tuple | None, loc) -> dict[str, PointMass]:
    """The panel's ``masses`` (checked values of ``schema.MASS``) as :class:`PointMass`;
    for a box (``box`` = (length, width, thickness)) the body must come within ``radius``."""
    out = {}
    for name, v in (values or {}).items():
        where = loc.child(name)
        if box is not None:
            gap = box_distance(v["at"], *box)
            if gap > v["radius"]:
                raise where.child("radius").error(
                    f"no body within radius {v['radius']:g} m of the mass's point (the panel "
                    f"is {gap:.4g} m away)")
        out[name] = PointMass(name, v["at"], v["mass"], v["inertia"], v["radius"], str(where))
    return out


def read_applied(values: dict, faces: dict, box: tuple | None, loc) -> dict:
    """The panel's ``applied`` loads (checked values of ``schema.APPLIED``) as
    :class:`PointLoad` / :class:`FaceLoad`; ``faces`` the facet groups a load may take,
    name -> mesh tags (None: found by name) or why not (a string): a box's
    ``BOX_FACE_GROUPS``, a drawing's ``drawing.face_groups``."""
    out = {}
    for name, v in (values or {}).items():
        where = loc.child(name)
        point = v["at"] is not None or v["force"] is not None
        face = v["on"] is not None or v["traction"] is not None or v["pressure"] is not None
        if point == face or (face and (v["traction"] is None) == (v["pressure"] is None)):
            raise where.error("give exactly one of: `at` with `force`; `on` with `traction`; "
                              "`on` with `pressure`")
        if point:
            out[name] = _point_load(name, v, box, where)
        else:
            out[name] = _face_load(name, v, faces, where)
    return out


def _point_load(name: str, v: dict, box: tuple | None, where) -> PointLoad:
    for key in ("at", "force", "radius"):
        if v[key] is None:
            raise where.child(key).error(f"missing required key '{key}' of a point force")
    if box is not None:
        gap = box_distance(v["at"], *box)
        if gap > 1e-9 * max(box):
            raise where.child("at").error(
                f"point ({', '.join(f'{x:g}' for x in v['at'])}) lies outside the panel "
                f"0 <= x1 <= {box[0]:g}, |x2| <= {box[1] / 2:g}, |x3| <= {box[2] / 2:g}")
    return PointLoad(name, v["at"], v["force"], v["radius"], str(where))


def _face_load(name: str, v: dict, faces: dict, where) -> FaceLoad:
    if v["on"] is None:
        raise where.child("on").error("missing required key 'on' (the facet group loaded)")
    if v["radius"] is not None:
        raise where.child("radius").error("only for a point force (`at`)")
    on = v["on"]
    if on in CLAMP_NAMES and on not in faces:
        raise where.child("on").error(f"a load on the clamp ({on!r}) is carried by the "
                                      "frame directly: it does not load the panel")
    if on not in faces:
        known = [n for n, tags in faces.items() if not isinstance(tags, str)]
        more = _did_you_mean(on, known, empty="the drawing has no group a load can act on")
        raise where.child("on").error(f"unknown facet group {on!r}{more}")
    if isinstance(faces[on], str):
        raise where.child("on").error(faces[on])
    return FaceLoad(name, on, v["traction"], v["pressure"], str(where), faces[on])


def unit_functions(panel, names: tuple, t) -> np.ndarray:
    """(nt, len(names)): the time functions of a panel's unit applied loads by name
    (``LOAD`` for a pressure, ``LOAD.k`` for component k of a force or traction), as
    :mod:`flexdyn.fem.attachments` names them."""
    t = np.atleast_1d(np.asarray(t, float))
    cols = [fx.value(t) for fx in unit_expressions(panel, names)]
    return np.column_stack(cols) if cols else np.zeros((len(t), 0))


def unit_expressions(panel, names: tuple) -> list[Expr]:
    """The expressions of :func:`unit_functions`, by name."""
    out = []
    for name in names:
        load, _, k = name.partition(".")
        out.append(time_functions(panel.applied[load])[int(k) - 1 if k else 0])
    return out


def is_zero(fx) -> bool:
    """Whether a time function is the constant 0."""
    return fx.is_constant() and float(fx.value(0.0)) == 0.0


def unit_names(panel) -> tuple:
    """The unit applied loads' names (``Attachments.names``) from the scene alone: a
    pressure ``LOAD``, a force's or traction's non-zero components ``LOAD.k``."""
    names = []
    for name, load in panel.applied.items():
        if isinstance(load, FaceLoad) and load.pressure is not None:
            names.append(name)
        else:
            names += [f"{name}.{k + 1}" for k, fx in enumerate(time_functions(load))
                      if not is_zero(fx)]
    return tuple(names)
