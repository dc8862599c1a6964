"""Stage 2 for panels drawn in gmsh (``geometry = "FILE"``: .geo, .msh, .step/.stp, .brep).

A surface drawing in the plane x3 = 0 is meshed in quadrangles and extruded here to
|x3| <= thickness/2 in layers of hexahedra; a solid one is meshed as drawn (tetrahedra, or
hexahedra where it recombines). Its clamp (physical groups of faces, or of outline curves
for a surface) becomes ``CLAMPED_TAG``; the faces of its other such groups keep tags of
their own for applied loads (``input.drawing.face_groups``). The drawing is checked against the
panel's keys when the scene is read (:func:`flexdyn.input.drawing.inspect_geometry`);
:func:`build_drawn` makes the gmsh model that :func:`flexdyn.fem.mesh.write_mesh` writes
(the cache rule, for boxes and drawings alike, is :mod:`flexdyn.fem.mesh`'s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexdyn.fem.mesh_file import invalid_cells
from flexdyn.input.drawing import FACE_TAG_BASE, Selection, check_cells, face_groups, \
    loaded_entities, mesh_drawing, mesh_elements, mesh_nodes, select_entities
from flexdyn.input.drawing_file import BOTTOM_TAG, CLAMPED_TAG, TOP_TAG, VOLUME_TAG, \
    GeometryError, open_drawing
from flexdyn.input.scene import Panel
from flexdyn.input.schema import MAX_CELLS

# DOLFINx 0.5's ``gmshio.model_to_mesh`` reads only the entities in physical groups, takes
# every group of the top dimension (two groups sharing a volume give duplicate cells), keeps
# one cell type (dropping the others silently) and gives a facet one tag only. So the drawn
# model is never handed to it: flexdyn meshes the drawing, checks the cells, and writes a new
# discrete gmsh model with one body group (VOLUME_TAG) and facet groups that do not overlap
# (CLAMPED_TAG; TOP_TAG and BOTTOM_TAG on the faces x3 = +-t/2 of an extruded surface;
# FACE_TAG_BASE + e on the faces of each drawn entity e of a group that can take loads,
# ``face_groups``: a group is then the tuple of its entities' tags, never overlapping).

HEX_OF_QUAD = {3: 5, 10: 12}      # gmsh types: the hexahedron of an extruded quadrangle,
QUAD_OF_LINE = {1: 3, 8: 10}      # the quadrangle of an extruded line (4/9, 2/3 nodes)
# quadrangle node orders: reversed orientation (4 and 9 nodes)
_FLIP = {4: [0, 3, 2, 1], 9: [0, 3, 2, 1, 7, 6, 5, 4, 8]}
# the 27-node hexahedron (gmsh type 12) of a 9-node quadrangle q extruded through three node
# levels b(ottom), m(id), t(op): gmsh's order of corners, edges, faces and centre
_HEX27 = [(0, "b"), (1, "b"), (2, "b"), (3, "b"), (0, "t"), (1, "t"), (2, "t"), (3, "t"),
          (4, "b"), (7, "b"), (0, "m"), (5, "b"), (1, "m"), (6, "b"), (2, "m"), (3, "m"),
          (4, "t"), (7, "t"), (5, "t"), (6, "t"), (8, "b"), (4, "m"), (7, "m"), (5, "m"),
          (6, "m"), (8, "t"), (8, "m")]
# the 9-node quadrangle of a 3-node line (ends a, b, middle c) extruded the same way
_QUAD9 = [(0, "b"), (1, "b"), (1, "t"), (0, "t"), (2, "b"), (1, "m"), (2, "t"), (0, "m"),
          (2, "m")]
_FACET_OF_CELL = {4: 2, 11: 9, 5: 3, 12: 10}   # tetrahedra: triangles; hexahedra: quadrangles


@dataclass
class _CellMesh:
    """A mesh to hand to DOLFINx: node coordinates, cells of one gmsh type (node indices
    from 0) and facet groups tag -> (gmsh type, node indices)."""

    x: np.ndarray
    kind: int
    cells: np.ndarray
    facets: dict


def _local(tags: np.ndarray, used: np.ndarray) -> np.ndarray:
    return np.searchsorted(used, tags)


def _extruded(sel: Selection, thickness: float, layers: int, order: int,
              loaded: list) -> _CellMesh:
    """The meshed surface drawing extruded to |x3| <= thickness/2 in ``layers`` layers of
    hexahedra (8 or 27 nodes), its quadrangles turned counter-clockwise about +x3 first;
    facet groups: the clamp curves' extruded faces, the faces x3 = +-thickness/2, and
    FACE_TAG_BASE + e the extruded faces of each ``loaded`` curve e (``face_groups``)."""
    kind, quads = mesh_elements(2, sel.body)
    check_cells(sel, kind)
    index, x = mesh_nodes()
    used = np.unique(quads)
    q = _local(quads, used)
    xy = x[[index[int(t)] for t in used], :2]
    c = xy[q[:, :4]]
    area2 = (c[:, :, 0] * np.roll(c[:, :, 1], -1, axis=1)
             - np.roll(c[:, :, 0], -1, axis=1) * c[:, :, 1]).sum(axis=1)
    q[area2 < 0] = q[area2 < 0][:, _FLIP[q.shape[1]]]
    n2, steps = len(used), order * layers
    z = np.linspace(-thickness / 2, thickness / 2, steps + 1)
    X = np.column_stack([np.tile(xy, (steps + 1, 1)), np.repeat(z, n2)])

    def at(local, level):
        return local + level * n2

    def lift(table, nodes, k):
        level = {"b": 2 * k, "m": 2 * k + 1, "t": 2 * k + 2}
        return np.column_stack([at(nodes[:, i], level[s]) for i, s in table])

    def sides(curves):          # the extruded faces of outline curves: (gmsh type, nodes)
        line_kind, lines = mesh_elements(1, curves)
        ln = _local(lines, used)
        if order == 1:
            faces = [np.column_stack([at(ln[:, 0], k), at(ln[:, 1], k), at(ln[:, 1], k + 1),
                                      at(ln[:, 0], k + 1)]) for k in range(layers)]
        else:
            faces = [lift(_QUAD9, ln, k) for k in range(layers)]
        return QUAD_OF_LINE[line_kind], np.vstack(faces)

    if order == 1:
        cells = [np.hstack([at(q, k), at(q, k + 1)]) for k in range(layers)]
    else:
        cells = [lift(_HEX27, q, k) for k in range(layers)]
    facets = {CLAMPED_TAG: sides(sel.clamp)}
    facet_kind = facets[CLAMPED_TAG][0]
    facets.update({TOP_TAG: (facet_kind, at(q, steps)), BOTTOM_TAG: (facet_kind, at(q, 0))})
    facets.update({FACE_TAG_BASE + e: sides([e]) for e in loaded})
    return _CellMesh(X, HEX_OF_QUAD[kind], np.vstack(cells), facets)


def _solid(sel: Selection, loaded: list) -> _CellMesh:
    """The meshed solid drawing's body cells, its clamp faces and FACE_TAG_BASE + e the
    faces of each ``loaded`` surface e (``face_groups``), its nodes renumbered."""
    kind, cells = mesh_elements(3, sel.body)
    check_cells(sel, kind)
    index, x = mesh_nodes()
    used = np.unique(cells)

    def faces(surfaces, key, what):
        facet_kind, nodes = mesh_elements(2, surfaces)
        if facet_kind != _FACET_OF_CELL[kind]:
            raise GeometryError(key, f"{what}'s faces are not faces of the body's cells")
        if not np.all(np.isin(nodes, used)):
            raise GeometryError(key, f"{what}'s mesh does not match the body's")
        return facet_kind, _local(nodes, used)

    facets = {CLAMPED_TAG: faces(sel.clamp, "clamp", "the clamp")}
    facets.update({FACE_TAG_BASE + e: faces([e], "geometry", f"surface {e}") for e in loaded})
    return _CellMesh(x[[index[int(t)] for t in used]], kind, _local(cells, used), facets)


def _add_discrete_model(name: str, cm: _CellMesh) -> None:
    """A new current gmsh model holding ``cm``: one volume entity in the physical group
    VOLUME_TAG, one surface entity per facet group (physical group = its tag)."""
    import gmsh

    gmsh.model.add(name)
    gmsh.model.addDiscreteEntity(3, 1)
    n = len(cm.x)
    gmsh.model.mesh.addNodes(3, 1, np.arange(1, n + 1), cm.x.ravel())
    first = len(cm.cells) + 1
    gmsh.model.mesh.addElements(3, 1, [cm.kind], [np.arange(1, first)],
                                [(cm.cells + 1).ravel()])
    for tag, (kind, nodes) in cm.facets.items():
        gmsh.model.addDiscreteEntity(2, tag)
        gmsh.model.mesh.addElements(2, tag, [kind], [np.arange(first, first + len(nodes))],
                                    [(nodes + 1).ravel()])
        first += len(nodes)
        gmsh.model.addPhysicalGroup(2, [tag], tag)
    gmsh.model.addPhysicalGroup(3, [1], VOLUME_TAG)


def build_drawn(panel: Panel) -> None:
    """Mesh the panel's drawing (``panel.geometry``) and make the current gmsh model the
    mesh DOLFINx is given (``_add_discrete_model``); GeometryError on cells DOLFINx cannot
    take (their types) or that are inverted or degenerate (``mesh_file.invalid_cells``)."""
    g, m = panel.geometry, panel.mesh
    open_drawing(g.path)
    sel = select_entities(g.clamp, g.body)
    order = m.geometry_order
    mesh_drawing(sel, m.size, order, g.premeshed)
    reason = invalid_cells(sel.dim, sel.body)
    if reason:
        raise GeometryError("geometry", f"{g.path.name}: {reason}")
    loaded = loaded_entities(face_groups(sel, g.clamp))
    cm = (_extruded(sel, panel.thickness, m.layers, order, loaded) if sel.dim == 2
          else _solid(sel, loaded))
    if len(cm.cells) > MAX_CELLS:
        raise GeometryError("mesh.size", f"the mesh has {len(cm.cells)} cells "
                            f"(limit {MAX_CELLS})")
    _add_discrete_model(f"{panel.name}-flexdyn", cm)
