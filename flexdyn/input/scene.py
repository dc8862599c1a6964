"""Scene loader: a TOML scene file validated against :mod:`flexdyn.input.schema` into dataclasses.

Every problem is an :class:`~flexdyn.errors.InputError` whose ``where`` is
``"FILE: dotted.key"`` (``"FILE"`` for file-level problems) and whose reason is one line.
A panel drawn in gmsh (``geometry = "FILE"``) has its keys checked against the drawing
(:func:`flexdyn.input.drawing.inspect_geometry`), its length scale, default mesh and
monitor from it (:func:`drawn_panel`).
"""

from __future__ import annotations

import functools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flexdyn.input import attached, schema
from flexdyn.input.drawing import inspect_geometry
from flexdyn.input.drawing_file import GeometryError, file_digest
from flexdyn.input.frames import GROUND, Frame, read_frames
from flexdyn.input.loc import Loc, _did_you_mean, _frozen, _key_text, only_with, zeros_factory
from flexdyn.input.values import check_table


# --- data objects ---------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Material:
    """Isotropic St Venant-Kirchhoff material: ``E`` (Pa), ``nu``, ``rho`` (kg/m^3)."""

    name: str
    E: float
    nu: float
    rho: float


@dataclass(frozen=True, eq=False)
class Damping:
    """Rayleigh damping C = alpha M + beta K_e (FORMULATION.md section 8)."""

    alpha: float = 0.0
    beta: float = 0.0

    def __bool__(self) -> bool:
        return self.alpha > 0 or self.beta > 0

    def ratios(self, omega: np.ndarray) -> np.ndarray:
        """Modal damping ratios zeta_i = alpha / (2 w_i) + beta w_i / 2 at w_i (rad/s)."""
        w = np.asarray(omega, dtype=float)
        return self.alpha / (2 * w) + self.beta * w / 2


@dataclass(frozen=True, eq=False)
class MeshSpec:
    """A panel's mesh: a box's elements along x1, x2 (``nx``, ``ny``; None for a drawn
    panel), a drawn panel's target ``size`` (None for a box or a .msh file), the layers
    through x3 and the polynomial orders."""

    nx: int | None
    ny: int | None
    layers: int
    order: int
    geometry_order: int = 2
    element: str = "solid"
    grading: float = 1.0
    size: float | None = None


@dataclass(frozen=True, eq=False)
class Geometry:
    """A panel drawn in gmsh (``geometry = "FILE"``, :func:`flexdyn.input.drawing.inspect_geometry`).

    ``path`` is resolved, ``digest`` the sha256 of its content (the mesh cache key),
    ``clamp`` and ``body`` the physical groups named in the scene, ``kind`` "surface"
    (extruded by flexdyn) or "solid", ``where`` the panel's place in the scene file
    (``"FILE: panels.NAME"``) for errors found when it is meshed. ``far_point`` is the body
    point farthest from the clamp (at distance ``Panel.length``), ``lower``/``upper`` the
    bounding box of the body."""

    path: Path
    digest: str
    clamp: tuple[str, ...]
    body: str | None
    kind: str
    premeshed: bool
    where: str
    far_point: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


@dataclass(frozen=True, eq=False)
class Panel:
    """A panel clamped to ``frame``; ``origin``/``rotation`` place it in the frame.

    A box (``geometry`` None) is 0 <= x1 <= length, |x2| <= width/2, |x3| <= thickness/2,
    clamped at x1 = 0. A drawn panel has the drawing's coordinates; its ``length`` is its
    length scale, the largest distance of a body point from the clamp (every rule that
    uses a panel's length uses it), ``width`` its extent in x2 and ``thickness`` the
    extrusion of a surface drawing or a solid's extent in x3."""

    name: str
    frame: str
    origin: np.ndarray
    rotation: np.ndarray
    length: float
    width: float
    thickness: float
    material: Material
    mesh: MeshSpec
    monitors: dict[str, np.ndarray]
    n_modes: int
    damping: Damping = Damping()
    geometry: Geometry | None = None
    masses: dict = field(default_factory=dict)     # name -> attached.PointMass
    applied: dict = field(default_factory=dict)    # name -> attached.PointLoad / FaceLoad


@dataclass(frozen=True, eq=False)
class Scene:
    """A validated scene; ``frames`` is ordered so that parents come before children."""

    name: str
    path: Path
    t_end: float
    dt: float | None
    output_dt: float | None
    rho_inf: float
    description: str
    materials: dict[str, Material]
    frames: dict[str, Frame]
    panels: dict[str, Panel]
    gravity: np.ndarray = field(default_factory=zeros_factory(3))
    rtol: float | None = None      # error-controlled steps (``--rtol``), None: fixed steps

    @property
    def dynamic_frames(self) -> tuple[str, ...]:
        """Names of the dynamic frames (a torque-driven hinge or a free body), in the order
        of ``frames``."""
        return tuple(name for name, frame in self.frames.items() if frame.is_dynamic)


# --- panels ---------------------------------------------------------------------------


def _reference(name: str, known: dict, what: str, loc: Loc) -> None:
    if name not in known:
        raise loc.error(f"unknown {what} {name!r}{_did_you_mean(name, list(known))}")


def default_element(width: float, thickness: float) -> str:
    """``sri`` for a plate or strip (width >= PLATE_WIDTH_RATIO thickness: x3 is its thin
    direction and its transverse shear locks), ``solid`` for a bar of compact section."""
    return "sri" if width >= schema.PLATE_WIDTH_RATIO * thickness else "solid"


def default_grading(element: str, length: float, width: float) -> float:
    """PLATE_GRADING for an ``sri`` plate (width >= PLATE_ASPECT length): the stress
    singularities at the clamped edge's corners spoil uniform meshes; 1 (uniform) for a
    strip or a bar, whose modes want the tip resolved as well as the root."""
    plate = element == "sri" and width >= schema.PLATE_ASPECT * length
    return schema.PLATE_GRADING if plate else 1.0


def _orders(values: dict[str, Any], loc: Loc) -> tuple[int, int]:
    order = values["order"]
    geometry = values["geometry_order"] or min(order, 2)
    if geometry > order:
        raise loc.child("geometry_order").error(
            f"must not exceed the displacement order {order}, got {geometry}")
    return order, geometry


def _mesh(values: dict[str, Any], panel: dict[str, Any], loc: Loc) -> MeshSpec:
    """A box's mesh (``nx``, ``ny`` default ``schema.BOX_NX``, ``BOX_NY``)."""
    only_with(values, ("size",), loc, "for a box (`size` is for a panel with `geometry`)")
    nx = values["nx"] or schema.BOX_NX
    ny = values["ny"] or schema.BOX_NY
    cells = nx * ny * values["layers"]
    if cells > schema.MAX_CELLS:
        raise loc.error(f"mesh too large: nx*ny*layers = {cells} cells "
                        f"(limit {schema.MAX_CELLS})")
    order, geometry = _orders(values, loc)
    element = values["element"] or default_element(panel["width"], panel["thickness"])
    grading = values["grading"] or default_grading(element, panel["length"], panel["width"])
    return MeshSpec(nx, ny, values["layers"], order, geometry, element, grading)


def _monitors(values: dict[str, Any], loc: Loc) -> dict[str, np.ndarray]:
    length, width, thickness = values["length"], values["width"], values["thickness"]
    points = values["monitors"]
    if points is None:
        return {"tip": _frozen(np.array([length, 0.0, 0.0]))}
    tol = schema.MONITOR_TOLERANCE * max(length, width, thickness)
    for name, (x1, x2, x3) in points.items():
        if not (-tol <= x1 <= length + tol and abs(x2) <= width / 2 + tol
                and abs(x3) <= thickness / 2 + tol):
            raise loc.child(name).error(
                f"monitor ({x1:g}, {x2:g}, {x3:g}) lies outside the panel "
                f"0 <= x1 <= {length:g}, |x2| <= {width / 2:g}, |x3| <= {thickness / 2:g}")
    return points


# --- panels drawn in gmsh (README, "Panels drawn in gmsh") ---------------------------


def _child(loc: Loc, dotted: str) -> Loc:
    for part in dotted.split("."):
        loc = loc.child(part)
    return loc


@functools.lru_cache(maxsize=64)
def _inspect(path: str, digest: str, clamp: tuple, body: str | None,
             thickness: float | None, size: float | None, points: tuple, layers: int):
    """``drawing.inspect_geometry`` once per drawing and keys (scenes are loaded again and
    again by sweeps); ``digest`` keys a changed file."""
    return inspect_geometry(Path(path), clamp, body, thickness, size,
                                 {k: np.array(p) for k, p in points}, layers)


def drawn_panel(name: str, values: dict[str, Any], materials: dict[str, Material],
                 loc: Loc, base: Path) -> Panel:
    """A panel drawn in gmsh: its keys checked against the drawing (``drawing.inspect_geometry``,
    the errors naming the key at fault), its length scale and default monitor from it, its
    applied loads' facet groups among the drawing's (``drawing.face_groups``)."""
    only_with(values, ("length", "width"), loc, "with `geometry` (the drawing gives the "
               "panel's shape; its length scale is its largest distance from the clamp)")
    mesh_values, mesh_loc = values["mesh"], loc.child("mesh")
    only_with(mesh_values, ("nx", "ny", "grading"), mesh_loc,
               "with `geometry` (give `size`, the target element size)")
    if values["clamp"] is None:
        raise loc.child("clamp").error("missing required key 'clamp' (the physical group(s) "
                                       "of the drawing held by the frame)")
    path = (base / values["geometry"]).resolve()
    points = values["monitors"] or {}
    try:
        digest = file_digest(path) if path.is_file() else ""
        info = _inspect(str(path), digest, values["clamp"], values["body"],
                        values["thickness"], mesh_values["size"],
                        tuple((k, tuple(map(float, p))) for k, p in points.items()),
                        mesh_values["layers"])
    except GeometryError as err:
        raise _child(loc, err.key).error(err.reason) from None
    except OSError as err:
        raise loc.child("geometry").error(f"cannot read {path}: {err.strerror or err}") \
            from None
    lower, upper = np.array(info.lower), np.array(info.upper)
    extent = upper - lower
    width = float(extent[1])
    thickness = values["thickness"] if info.kind == "surface" else float(extent[2])
    order, geometry_order = _orders(mesh_values, mesh_loc)
    size = mesh_values["size"]
    if size is None and not info.premeshed:
        size = schema.DRAWN_SIZE_FRACTION * float(max(extent[0], extent[1]))
    element = mesh_values["element"] or (default_element(min(extent[0], extent[1]), thickness)
                                         if info.kind == "surface" else "solid")
    spec = MeshSpec(None, None, mesh_values["layers"], order, geometry_order, element, 1.0,
                    size)
    drawing = Geometry(path, digest, values["clamp"], values["body"], info.kind,
                       info.premeshed, str(loc), _frozen(np.array(info.far_point)),
                       _frozen(lower), _frozen(upper))
    monitors = values["monitors"] or {"tip": _frozen(np.array(info.far_point))}
    return Panel(name, values["frame"], values["origin"], values["rotation"], info.length,
                 width, thickness, materials[values["material"]], spec, monitors,
                 values["n_modes"], Damping(**values["damping"]), drawing,
                 *attachments(values, info.faces, None, loc))


def _panel(name: str, values: dict[str, Any], materials: dict[str, Material],
           frames: dict[str, Frame], loc: Loc, base: Path) -> Panel:
    _reference(values["frame"], frames, "frame", loc.child("frame"))
    _reference(values["material"], materials, "material", loc.child("material"))
    if values["geometry"] is not None:
        return drawn_panel(name, values, materials, loc, base)
    only_with(values, ("clamp", "body"), loc, "without `geometry` (a box is clamped at "
               "x1 = 0)")
    for key in ("length", "width", "thickness"):
        if values[key] is None:
            raise loc.child(key).error(f"missing required key '{key}' (or draw the panel: "
                                       "`geometry`)")
    box = (values["length"], values["width"], values["thickness"])
    return Panel(name, values["frame"], values["origin"], values["rotation"],
                 values["length"], values["width"], values["thickness"],
                 materials[values["material"]], _mesh(values["mesh"], values, loc.child("mesh")),
                 _monitors(values, loc.child("monitors")), values["n_modes"],
                 Damping(**values["damping"]), None,
                 *attachments(values, attached.BOX_FACE_GROUPS, box, loc))


def attachments(values: dict[str, Any], faces: dict, box: tuple | None, loc: Loc) -> tuple:
    """(masses, applied) of a panel (:mod:`flexdyn.input.attached`); ``faces`` the facet
    groups its loads may take (``attached.read_applied``), ``box`` its dimensions (None for
    a drawing: its points are checked against the mesh)."""
    return (attached.read_masses(values["masses"], box, loc.child("masses")),
            attached.read_applied(values["applied"], faces, box, loc.child("applied")))


# --- reading --------------------------------------------------------------------------


def _read_toml(path: str | Path) -> dict[str, Any]:
    loc = Loc(str(path))
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise loc.error("file not found") from None
    except IsADirectoryError:
        raise loc.error("is a directory, not a scene file") from None
    except OSError as err:
        raise loc.error(f"cannot read file: {err.strerror or err}") from None
    except UnicodeDecodeError as err:
        raise loc.error(f"not UTF-8 text (bad byte at offset {err.start})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise loc.error(f"TOML syntax error: {err}") from None


# --- overrides ------------------------------------------------------------------------


def _override_items(overrides: dict, prefix: tuple = ()) -> list[tuple[tuple, Any]]:
    """(key path, value) of each override: dotted keys split, nested dicts flattened."""
    items = []
    for name, value in overrides.items():
        parts = prefix + tuple(str(name).split("."))
        if isinstance(value, dict):
            items += _override_items(value, parts)
        else:
            items.append((parts, value))
    return items


def _check_override(parts: tuple, data: dict, loc: Loc) -> None:
    """The key path ``parts`` names a key of the schema (in a named table only one the
    scene has), else an InputError naming the override's key."""
    table, node, i = schema.SCENE, data, 0
    while True:
        name, loc = parts[i], loc.child(parts[i])
        if name not in table.names():
            more = _did_you_mean(name, table.names(), "allowed")
            raise loc.error(f"override of unknown key {name!r}{more}")
        key, rest = table.key(name), parts[i + 1:]
        node = node.get(name) if isinstance(node, dict) else None
        if not rest or (key.kind == "points" and len(rest) == 1):
            return
        if key.kind in ("tables", "items"):
            loc = loc.child(rest[0])
            if not isinstance(node, dict) or rest[0] not in node:
                raise loc.error(f"override of {rest[0]!r}: the scene has no [{name}.{rest[0]}]")
            node, i = node[rest[0]], i + 1
        elif key.kind != "table":
            raise loc.error(f"override {'.'.join(parts)!r}: {name!r} has no sub-keys")
        if i + 1 == len(parts):
            return
        table, i = key.table, i + 1


def apply_overrides(data: dict, overrides: dict, loc: Loc) -> dict:
    """A copy of the raw scene ``data`` with ``overrides`` (dotted keys or nested dicts,
    e.g. ``{"panels.plate1.mesh.nx": 8, "t_end": 12}``) merged in, each key checked
    against the schema (``_check_override``); values are validated later with the rest."""
    merged = json.loads(json.dumps(data))   # raw TOML data: plain, JSON-safe values
    for parts, value in _override_items(overrides):
        _check_override(parts, merged, loc)
        node = merged
        for name in parts[:-1]:
            node = node.setdefault(name, {})
        node[parts[-1]] = value
    return merged


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value) if isinstance(value, int) or math.isfinite(value) else \
            {math.inf: "inf", -math.inf: "-inf"}.get(value, "nan")
    if isinstance(value, str):
        return json.dumps(value)               # a TOML basic string
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_key_text(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"not a TOML value: {type(value)}")


def dump_toml(data: dict, header: tuple = ()) -> str:
    """Raw scene data as TOML text: plain keys first, then ``[a.b]`` tables (inline
    tables for tables of plain values below the second level); ``tomllib`` reads it back
    to ``data``."""
    plain = {k: v for k, v in data.items() if not isinstance(v, dict) or len(header) >= 2}
    lines = ["", f"[{'.'.join(_key_text(h) for h in header)}]"] if header and plain else []
    lines += [f"{_key_text(k)} = {_toml_value(v)}" for k, v in plain.items()]
    for k, v in data.items():
        if k not in plain:
            lines.append(dump_toml(v, header + (k,)))
    return "\n".join(lines) + ("\n" if lines and not header else "")


def write_scene(path: str | Path, overrides: dict, out: str | Path) -> Path:
    """Write the scene file ``path`` with ``overrides`` merged in (``apply_overrides``) to
    ``out`` and validate it (``load_scene``): a file others (``flexdyn render``) can read."""
    data = apply_overrides(_read_toml(path), overrides, Loc(f"{path} (overrides)"))
    for panel in data.get("panels", {}).values():   # drawings relative to the scene file:
        if isinstance(panel, dict) and isinstance(panel.get("geometry"), str):  # kept so
            panel["geometry"] = str((Path(path).parent / panel["geometry"]).resolve())
    Path(out).write_text(f"# {Path(path).name} with overrides {json.dumps(overrides)}\n"
                         + dump_toml(data))
    load_scene(out)
    return Path(out)


# --- entry points ---------------------------------------------------------------------


def load_scene(path: str | Path, overrides: dict | None = None) -> Scene:
    """Read and validate a scene file, with keys replaced by ``overrides``.

    Parameters
    ----------
    path
        The TOML file; error messages name it as given.
    overrides
        Values replacing (or adding) keys before validation: dotted keys or nested dicts,
        e.g. ``{"panels.plate1.mesh.nx": 8, "t_end": 12}`` (``apply_overrides``).

    Raises
    ------
    InputError
        For any problem, with ``where = "PATH: dotted.key"`` (``"PATH (overrides): ..."``
        for a value that came from an override) and a one-line reason.
    """
    loc = Loc(str(path))
    data = _read_toml(path)
    if overrides:
        loc = Loc(f"{path} (overrides)")
        data = apply_overrides(data, overrides, loc)
    top = check_table(data, schema.SCENE, loc)
    if not top["panels"]:
        raise loc.child("panels").error("at least one panel is required")
    materials = {name: Material(name, **values) for name, values in top["materials"].items()}
    frames = read_frames(top["frames"], loc.child("frames"))
    base = Path(path).resolve().parent
    panels = {name: _panel(name, values, materials, frames, loc.child("panels").child(name),
                           base) for name, values in top["panels"].items()}
    return Scene(top["name"], Path(path), top["t_end"], top["dt"], top["output_dt"],
                 top["rho_inf"], top["description"], materials, frames, panels,
                 top["gravity"], top["rtol"])


def frame_chain(scene: Scene, frame_name: str) -> list[Frame]:
    """The frames from the root down to ``frame_name`` (root first)."""
    chain = []
    name = frame_name
    while name != GROUND:
        frame = scene.frames[name]
        chain.append(frame)
        name = frame.parent
    return chain[::-1]
