"""A panel drawn in gmsh (``geometry = "FILE"``: .geo, .msh, .step/.stp, .brep), read when
the scene is: :func:`inspect_geometry` checks the drawing against the panel's keys and
gives its length scale, measure and the faces its loads may name (:func:`face_groups`).
The drawing's body and clamp (:func:`select_entities`), its meshing (:func:`mesh_drawing`)
and its mesh's nodes and elements are also the mesh builder's (:mod:`flexdyn.fem.drawn`).
The file itself (kinds, digest, opening) is :mod:`flexdyn.input.drawing_file`'s.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexdyn.input.distance import segment_distance, triangle_distance
from flexdyn.input.drawing_file import BOTTOM_TAG, GEOMETRY_SUFFIXES, TOP_TAG, GeometryError, \
    gmsh_error, open_drawing, start_gmsh
from flexdyn.input.loc import _did_you_mean
from flexdyn.input.schema import MAX_CELLS

FACE_TAG_BASE = 100
# gmsh element types DOLFINx 0.5 takes (one per mesh): tetrahedra 4/10, hexahedra 8/27 nodes
SOLID_CELLS = {4: 1, 11: 2, 5: 1, 12: 2}            # type -> geometry order
SURFACE_CELLS = {3: 1, 10: 2}                       # quadrangles 4/9 nodes (extruded)
# per tetrahedral cell, cells ~ TET_CELLS_PER_VOLUME volume / size^3 (regular tetrahedra)
TET_CELLS_PER_VOLUME = 6 * 2 ** 0.5
PROBE_DIVISIONS = 30       # the probe mesh (checks, length scale): bounding box / 30


@dataclass(frozen=True)
class GeometryInfo:
    """What a panel drawing is, from ``inspect_geometry`` (all in the drawing's coordinates).

    ``length`` is the panel's length scale, the largest distance of a body point from the
    clamp, reached at ``far_point``; ``lower``/``upper`` the bounding box (the extruded one
    for a surface); ``measure`` the body's area (surface) or volume (solid)."""

    kind: str               # "surface" (extruded by flexdyn) or "solid"
    length: float
    far_point: tuple
    lower: tuple
    upper: tuple
    measure: float
    premeshed: bool         # a .msh file: meshed as given
    faces: dict             # what a load's `on` may name: ``face_groups``


@dataclass
class Selection:
    """The body and clamp entities of an opened drawing."""

    dim: int                 # 2: surface (extruded), 3: solid
    body: list
    clamp: list
    groups: dict
    bounding: Counter        # entity one dimension below -> how many body entities it bounds


def _physical_groups() -> dict:
    """name -> (dim, [entity tags]) of the opened model's physical groups (unnamed ones
    as their number)."""
    import gmsh

    groups = {}
    for dim, tag in gmsh.model.getPhysicalGroups():
        name = gmsh.model.getPhysicalName(dim, tag) or str(tag)
        entities = [int(e) for e in gmsh.model.getEntitiesForPhysicalGroup(dim, tag)]
        old = groups.get(name, (dim, []))
        groups[name] = (dim, old[1] + entities) if old[0] == dim else (dim, entities)
    return groups


def _group(groups: dict, name: str, dim: int, key: str, what: str) -> list:
    if name not in groups:
        known = [n for n, (d, _) in groups.items() if d == dim]
        more = _did_you_mean(name, known, f"its {what} groups", f"it has no {what} groups")
        raise GeometryError(key, f"no physical group {name!r} in the geometry{more}")
    gdim, entities = groups[name]
    if gdim != dim:
        raise GeometryError(key, f"physical group {name!r} holds {_DIM_NAMES[gdim]}s, "
                            f"not {what}s")
    if not entities:
        raise GeometryError(key, f"physical group {name!r} is empty")
    return entities


_DIM_NAMES = {0: "point", 1: "curve", 2: "surface", 3: "volume"}


def select_entities(clamp: tuple, body: str | None) -> Selection:
    """Body and clamp entities of the opened drawing (``GeometryError`` naming the key)."""
    import gmsh

    entities = gmsh.model.getEntities()
    dim = max((d for d, _ in entities), default=-1)
    if dim < 2:
        raise GeometryError("geometry", "no surface or volume in the geometry "
                            f"(found {len(entities)} points and curves)")
    groups = _physical_groups()
    what = _DIM_NAMES[dim]
    if body is not None:
        body_tags = _group(groups, body, dim, "body", what)
    else:
        top = [n for n, (d, _) in groups.items() if d == dim]
        if len(top) > 1:
            raise GeometryError("body", f"the geometry has {len(top)} {what} groups "
                                f"({', '.join(top)}): name the panel's with body = \"...\"")
        body_tags = groups[top[0]][1] if top else [t for d, t in entities if d == dim]
    if not clamp:
        raise GeometryError("clamp", "empty: name the physical group(s) held by the frame")
    face = _DIM_NAMES[dim - 1]
    clamp_tags = sorted({t for name in clamp
                         for t in _group(groups, name, dim - 1, "clamp", face)})
    bounding = Counter(abs(t) for _, t in gmsh.model.getBoundary(
        [(dim, t) for t in body_tags], combined=False, oriented=False))
    off = [t for t in clamp_tags if t not in bounding]
    if off:
        raise GeometryError("clamp", f"{face}(s) {', '.join(map(str, off))} of the clamp "
                            f"are not on the boundary of the body")
    return Selection(dim, sorted(body_tags), clamp_tags, groups, bounding)


def face_groups(sel: Selection, clamp: tuple) -> dict:
    """What a load's ``on`` may name on the opened drawing: name -> the mesh's facet tags of
    its faces (a tuple), or why a load may not act there (one line). A physical group one
    dimension below the body (outline curves of a surface drawing: their extruded faces;
    faces of a solid) takes loads when each of its entities bounds exactly one body entity
    (the body's boundary, not a line or face between two of its parts) and none is clamped;
    entity e's faces are the mesh's group FACE_TAG_BASE + e. A surface drawing's ``top`` and
    ``bottom`` are its faces x3 = +-t/2."""
    dim, face, bounding = sel.dim - 1, _DIM_NAMES[sel.dim - 1], sel.bounding
    out = {"top": (TOP_TAG,), "bottom": (BOTTOM_TAG,)} if sel.dim == 2 else {}
    for name, (gdim, entities) in sel.groups.items():
        inner = sorted({e for e in entities if bounding[e] != 1})
        clamped = sorted(set(entities) & set(sel.clamp))
        if gdim != dim:
            out.setdefault(name, f"physical group {name!r} holds {_DIM_NAMES[gdim]}s, not "
                           f"{face}s: a load acts on {face}s of the body's boundary")
        elif name in out:
            out[name] = (f"the drawing's {face} group {name!r} has the name of the extruded "
                         f"face x3 = {'+' if name == 'top' else '-'}t/2: rename it")
        elif name in clamp or clamped:
            out[name] = (f"{face}(s) {', '.join(map(str, clamped))} of {name!r} are the "
                         "clamp's: a load there is carried by the frame directly")
        elif inner:
            out[name] = (f"{face}(s) {', '.join(map(str, inner))} of {name!r} are not on "
                         "the boundary of the body")
        else:
            out[name] = tuple(FACE_TAG_BASE + e for e in sorted(set(entities)))
    return out


def loaded_entities(faces: dict) -> list:
    """The drawing's entities whose faces the mesh keeps for loads (``face_groups``)."""
    return sorted({t - FACE_TAG_BASE for tags in faces.values() if isinstance(tags, tuple)
                   for t in tags if t >= FACE_TAG_BASE})


def _set_size(size: float) -> None:
    import gmsh

    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 1)
    gmsh.option.setNumber("Mesh.MeshSizeMin", 0.0)
    gmsh.option.setNumber("Mesh.MeshSizeMax", size)


def mesh_drawing(sel: Selection, size: float | None, order: int, premeshed: bool) -> None:
    """Mesh the opened drawing: surfaces in quadrangles (Frontal-Delaunay, blossom full-quad
    recombination), volumes as the drawing says (tetrahedra unless it recombines); then
    ``setOrder(order)`` (complete: 9-node quadrangles, 27-node hexahedra)."""
    import gmsh

    try:
        if not premeshed:
            if size is not None:
                _set_size(size)
            if sel.dim == 2:
                gmsh.option.setNumber("Mesh.Algorithm", 6)
                gmsh.option.setNumber("Mesh.RecombineAll", 1)
                gmsh.option.setNumber("Mesh.RecombinationAlgorithm", 3)
            gmsh.model.mesh.generate(sel.dim)
            if sel.dim == 2 and _has_triangles(sel.body):
                # blossom left triangles (coarse meshes of curved outlines): mesh at twice
                # the size and split every element into quadrangles
                gmsh.model.mesh.clear()
                if size is not None:
                    gmsh.option.setNumber("Mesh.MeshSizeMax", 2 * size)
                gmsh.option.setNumber("Mesh.SubdivisionAlgorithm", 1)
                gmsh.model.mesh.generate(2)
        gmsh.model.mesh.setOrder(order)
    except Exception as exc:
        raise GeometryError("geometry", f"gmsh failed to mesh it: {gmsh_error(exc)}") from None


def _has_triangles(surfaces: list) -> bool:
    import gmsh

    return any(gmsh.model.mesh.getElementProperties(int(t))[5] == 3
               for tag in surfaces for t in gmsh.model.mesh.getElementTypes(2, tag))


def mesh_nodes() -> tuple[dict, np.ndarray]:
    import gmsh

    tags, x, _ = gmsh.model.mesh.getNodes()
    return {int(t): i for i, t in enumerate(tags)}, np.asarray(x, dtype=float).reshape(-1, 3)


def mesh_elements(dim: int, tags: list) -> tuple[int, np.ndarray]:
    """(gmsh type, (n, nodes) node tags) of the elements of ``dim`` on entities ``tags``;
    GeometryError unless they are of one type."""
    import gmsh

    found: dict[int, list] = {}
    for tag in tags:
        types, _, nodes = gmsh.model.mesh.getElements(dim, tag)
        for t, n in zip(types, nodes):
            found.setdefault(int(t), []).append(np.asarray(n, dtype=np.int64))
    if not found:
        raise GeometryError("geometry", f"no {_DIM_NAMES[dim]} elements in the mesh")
    if len(found) > 1:
        names = [gmsh.model.mesh.getElementProperties(t)[0] for t in found]
        raise GeometryError("geometry", "mixed cell types " + ", ".join(names)
                            + " (DOLFINx 0.5 takes one cell type per mesh)")
    (kind, parts), = found.items()
    n = gmsh.model.mesh.getElementProperties(kind)[3]
    return kind, np.concatenate(parts).reshape(-1, n)


def check_cells(sel: Selection, kind: int) -> None:
    import gmsh

    name = gmsh.model.mesh.getElementProperties(kind)[0]
    allowed = SURFACE_CELLS if sel.dim == 2 else SOLID_CELLS
    if kind not in allowed:
        need = ("quadrangles (triangles are left: recombine the surface)" if sel.dim == 2 else
                "tetrahedra or hexahedra (no prisms or pyramids)")
        raise GeometryError("geometry", f"cells of type {name}: DOLFINx 0.5 needs {need}")


def _triangles(kind: int, nodes: np.ndarray) -> np.ndarray:
    """Corner triangles (n, 3) of triangle or quadrangle elements."""
    import gmsh

    corners = gmsh.model.mesh.getElementProperties(kind)[5]
    c = nodes[:, :corners]
    if corners == 3:
        return c
    return np.vstack([c[:, [0, 1, 2]], c[:, [0, 2, 3]]])


def _measure(dim: int, tags: list) -> float:
    """Area (dim 2) or volume (dim 3) of the meshed entities, by gmsh's Jacobians."""
    import gmsh

    total = 0.0
    for tag in tags:
        for kind in gmsh.model.mesh.getElementTypes(dim, tag):
            points, weights = gmsh.model.mesh.getIntegrationPoints(kind, "Gauss2")
            det = gmsh.model.mesh.getJacobians(kind, points, tag)[1]
            total += float((np.abs(det).reshape(-1, len(weights)) @ weights).sum())
    return total


def _clamp_distances(sel: Selection, index: dict, x: np.ndarray, points: np.ndarray):
    """Distance of ``points`` from the clamp (in the plane for a surface drawing: its
    extruded faces span the thickness)."""
    kind, nodes = mesh_elements(sel.dim - 1, sel.clamp)
    if sel.dim == 2:
        ends = np.vectorize(index.get)(nodes[:, :2])
        return segment_distance(points[:, :2], x[ends[:, 0], :2], x[ends[:, 1], :2])
    tri = np.vectorize(index.get)(_triangles(kind, nodes))
    return triangle_distance(points, x[tri])


def _body_nodes(sel: Selection, index: dict, x: np.ndarray) -> np.ndarray:
    import gmsh

    tags = set()
    for tag in sel.body:
        t, _, _ = gmsh.model.mesh.getNodes(sel.dim, tag, includeBoundary=True)
        tags.update(int(v) for v in t)
    return x[[index[t] for t in sorted(tags)]]


def _body_elements(sel: Selection) -> set:
    import gmsh

    return {int(e) for tag in sel.body for tags in gmsh.model.mesh.getElements(sel.dim, tag)[1]
            for e in tags}


def _inside(sel: Selection, elements: set, point: np.ndarray, thickness: float | None,
            tol: float) -> bool:
    """Whether ``point`` lies in the body: in a probe element of a body entity (a surface
    drawing: in the plane, |x3| <= t/2) or within ``tol`` of the drawn boundary."""
    import gmsh

    if sel.dim == 2 and abs(point[2]) > thickness / 2 + tol:
        return False
    q = [float(point[0]), float(point[1]), 0.0 if sel.dim == 2 else float(point[2])]
    try:
        if int(gmsh.model.mesh.getElementByCoordinates(*q, dim=sel.dim)[0]) in elements:
            return True
    except Exception:       # not in any element
        pass
    for _, tag in gmsh.model.getBoundary([(sel.dim, t) for t in sel.body], combined=False,
                                         oriented=False):
        try:
            closest = np.array(gmsh.model.getClosestPoint(sel.dim - 1, abs(tag), q)[0])
        except Exception:   # a discrete entity of a .msh: no exact geometry
            continue
        if np.linalg.norm(closest - q) <= tol:
            return True
    return False


def inspect_geometry(path: Path, clamp: tuple, body: str | None, thickness: float | None,
                     size: float | None, points: dict, layers: int = 1) -> GeometryInfo:
    """Open a panel drawing and check it against the panel's keys: its body and clamp
    groups (``select_entities``), a surface drawing in the plane x3 = 0 with a thickness, a solid
    without, the cells ``size`` would give, ``points`` (monitors) in the body. Its length
    scale and measure come from a probe mesh (bounding box / ``PROBE_DIVISIONS``, or the
    drawing's own mesh for a .msh). Raises ``GeometryError`` naming the key at fault.
    Serial and cheap (a 2D or coarse 3D mesh); every rank may call it."""
    import gmsh

    path = Path(path)
    if path.suffix.lower() not in GEOMETRY_SUFFIXES:
        raise GeometryError("geometry", f"unknown kind of file {path.name!r} (one of "
                            f"{', '.join(GEOMETRY_SUFFIXES)})")
    if not path.is_file():
        raise GeometryError("geometry", f"file not found: {path}")
    premeshed = path.suffix.lower() == ".msh"
    start_gmsh()
    try:
        open_drawing(path)
        sel = select_entities(tuple(clamp), body)
        lo, hi = (np.array(v) for v in _bounding_box(sel))
        scale = float(np.linalg.norm(hi - lo)) or 1.0
        _thickness_rule(sel, thickness)
        if premeshed and size is not None:
            raise GeometryError("mesh.size", f"not allowed with a mesh file ({path.name} is "
                                "meshed as given)")
        if not premeshed:
            _set_size(scale / PROBE_DIVISIONS)
        mesh_drawing(sel, None, 1, premeshed)
        index, x = mesh_nodes()
        body_x = _body_nodes(sel, index, x)
        lo, hi = _snapped(lo, hi, body_x, 1e-6 * scale)
        if sel.dim == 2:
            if max(abs(lo[2]), abs(hi[2])) > 1e-9 * scale:
                raise GeometryError("geometry", "a surface geometry must lie in the plane "
                                    f"x3 = 0 (its x3 spans {lo[2]:g} to {hi[2]:g})")
            lo[2], hi[2] = -thickness / 2, thickness / 2
            body_x[:, 2] = 0.0
        measure = _measure(sel.dim, sel.body)
        if size is not None:
            cells = (layers * measure / size ** 2 if sel.dim == 2
                     else TET_CELLS_PER_VOLUME * measure / size ** 3)
            if cells > MAX_CELLS:
                raise GeometryError("mesh.size", f"size {size:g} would give about "
                                    f"{cells:.3g} cells (limit {MAX_CELLS})")
        d = _clamp_distances(sel, index, x, body_x)
        far = body_x[int(np.argmax(d))].copy()
        tol, elements = 1e-9 * scale, _body_elements(sel)
        for name, point in points.items():
            if not _inside(sel, elements, np.asarray(point, dtype=float), thickness, tol):
                raise GeometryError(f"monitors.{name}", f"monitor ({', '.join(f'{v:g}' for v in point)})"
                                    f" lies outside the body drawn in {path.name}")
        return GeometryInfo("surface" if sel.dim == 2 else "solid", float(d.max()),
                            tuple(far), tuple(lo), tuple(hi), measure, premeshed,
                            face_groups(sel, tuple(clamp)))
    finally:
        gmsh.finalize()


def _thickness_rule(sel: Selection, thickness: float | None) -> None:
    if sel.dim == 2 and thickness is None:
        raise GeometryError("thickness", "a surface geometry needs thickness (it is "
                            "extruded to |x3| <= thickness/2)")
    if sel.dim == 3 and thickness is not None:
        raise GeometryError("thickness", "not allowed with a solid geometry (its "
                            "thickness is drawn)")


def _snapped(lo: np.ndarray, hi: np.ndarray, nodes: np.ndarray, tol: float) -> tuple:
    """The drawing's bounding box without OpenCASCADE's tolerance (its boxes are the shape's
    grown by 1e-7): each side at the body's farthest mesh node where one lies within
    ``tol`` of it (a vertex; a curved side keeps the drawn box)."""
    low, high = nodes.min(axis=0), nodes.max(axis=0)
    return np.where(low - lo <= tol, low, lo), np.where(hi - high <= tol, high, hi)


def _bounding_box(sel: Selection) -> tuple:
    import gmsh

    boxes = np.array([gmsh.model.getBoundingBox(sel.dim, t) for t in sel.body])
    if np.all(np.isfinite(boxes)) and np.all(boxes[:, 3:] >= boxes[:, :3]):
        return boxes[:, :3].min(axis=0), boxes[:, 3:].max(axis=0)
    _, x = mesh_nodes()                      # a discrete entity without a box: its nodes
    return x.min(axis=0), x.max(axis=0)
