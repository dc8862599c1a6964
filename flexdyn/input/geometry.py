"""Drawn panels (``geometry = "FILE"``) read from the scene: their keys checked against the
drawing (:func:`flexdyn.fem.drawn.inspect_geometry`), their length scale, default mesh and
monitor from it (README, "Panels drawn in gmsh"). Split from :mod:`flexdyn.input.scene`,
which calls :func:`drawn_panel` for a panel with ``geometry``.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import numpy as np

from flexdyn.input import attached, schema
from flexdyn.input.scene import (Damping, Geometry, Loc, Material, MeshSpec, Panel,
                                 _frozen, _orders, default_element)
from flexdyn.input.values import only_with


def _child(loc: Loc, dotted: str) -> Loc:
    for part in dotted.split("."):
        loc = loc.child(part)
    return loc


@functools.lru_cache(maxsize=64)
def _inspect(path: str, digest: str, clamp: tuple, body: str | None,
             thickness: float | None, size: float | None, points: tuple, layers: int):
    """``drawn.inspect_geometry`` once per drawing and keys (scenes are loaded again and
    again by sweeps); ``digest`` keys a changed file."""
    from flexdyn.fem.drawn import inspect_geometry

    return inspect_geometry(Path(path), clamp, body, thickness, size,
                                 {k: np.array(p) for k, p in points}, layers)


def drawn_panel(name: str, values: dict[str, Any], materials: dict[str, Material],
                 loc: Loc, base: Path) -> Panel:
    """A panel drawn in gmsh: its keys checked against the drawing (``drawn.inspect_geometry``,
    the errors naming the key at fault), its length scale and default monitor from it, its
    applied loads' facet groups among the drawing's (``drawn.face_groups``)."""
    from flexdyn.fem.drawing_file import GeometryError, file_digest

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
                 attached.read_masses(values["masses"], None, loc.child("masses")),
                 attached.read_applied(values["applied"], info.kind, None, loc.child("applied"),
                                       faces=info.faces))
