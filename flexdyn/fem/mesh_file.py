"""What every panel mesh file is, box or drawing: its physical groups, the gmsh session it is
written in, the cells' validity before a drawing's is written (``invalid_cells``) and the
shape of its cells read back from it.

Its physical groups (``VOLUME_TAG``, ``CLAMPED_TAG``, ``TOP_TAG``, ``BOTTOM_TAG``) and the gmsh
session (``start_gmsh``) are :mod:`flexdyn.input.drawing_file`'s, which a scene's drawings
are read by too.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexdyn.input.drawing_file import start_gmsh


# corner edges and, per corner, its three neighbours in right-handed order (gmsh's node
# order of tetrahedra and hexahedra; higher-order cells start with the same corners)
_TET_EDGES = [(0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3)]
_HEX_EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4),
              (0, 4), (1, 5), (2, 6), (3, 7)]
_TET_CORNERS = [(0, 1, 2, 3), (1, 2, 0, 3), (2, 0, 1, 3), (3, 0, 2, 1)]
_HEX_CORNERS = [(0, 1, 3, 4), (1, 2, 0, 5), (2, 3, 1, 6), (3, 0, 2, 7),
                (4, 7, 5, 0), (5, 4, 6, 1), (6, 5, 7, 2), (7, 6, 4, 3)]
_TETRAHEDRA = (4, 11)      # gmsh types of 4- and 10-node tetrahedra (else hexahedra 5, 12)


@dataclass(frozen=True)
class CellQuality:
    """The shape of a mesh's cells, from their corners.

    Attributes
    ----------
    cells
        Number of cells.
    aspect_ratio
        Largest over the cells of the longest over the shortest corner edge (for a panel
        extruded in layers: about the in-plane element size over the layer's thickness).
    min_scaled_jacobian
        Smallest over the cells and their corners of det(e1, e2, e3) / (|e1| |e2| |e3|) of
        the three edges from a corner (tetrahedra: times sqrt(2), and over the largest
        corner product): 1 for a cube or a regular tetrahedron, near 0 for a flattened
        cell, negative for a tangled one.
    """

    cells: int
    aspect_ratio: float
    min_scaled_jacobian: float


def cell_quality(kind: int, corners: np.ndarray) -> CellQuality:
    """:class:`CellQuality` of cells of gmsh type ``kind`` with corner coordinates
    ``corners`` (n, 4 or 8, 3)."""
    tet = kind in _TETRAHEDRA
    edges = _TET_EDGES if tet else _HEX_EDGES
    h = np.stack([np.linalg.norm(corners[:, a] - corners[:, b], axis=1) for a, b in edges])
    det, product = [], []
    for c, i, j, k in (_TET_CORNERS if tet else _HEX_CORNERS):
        e = corners[:, [i, j, k]] - corners[:, [c]]
        det.append(np.linalg.det(e))
        product.append(np.prod(np.linalg.norm(e, axis=2), axis=1))
    det, product = np.array(det), np.maximum(np.array(product), 1e-300)
    if tet:          # one Jacobian per cell (6 V): over its largest corner product
        sj = np.sqrt(2.0) * np.abs(det[0]) / product.max(axis=0)
    else:            # the cell's own orientation: a tangled corner has the other sign
        sj = (np.sign(det.sum(axis=0)) * det / product).min(axis=0)
    return CellQuality(len(corners), float((h.max(axis=0) / h.min(axis=0)).max()),
                       float(sj.min()))


def file_cell_quality(path: Path) -> CellQuality:
    """:func:`cell_quality` of the volume cells of a mesh file (serial; opens gmsh)."""
    import gmsh

    start_gmsh()
    try:
        gmsh.open(str(path))
        tags, x, _ = gmsh.model.mesh.getNodes()
        types, _, nodes = gmsh.model.mesh.getElements(3)
        kind = int(types[0])
        n = gmsh.model.mesh.getElementProperties(kind)[3]
        cells = np.asarray(nodes[0], dtype=np.int64).reshape(-1, n)
    finally:
        gmsh.finalize()
    index = np.empty(int(np.max(tags)) + 1, dtype=np.int64)
    index[np.asarray(tags, dtype=np.int64)] = np.arange(len(tags))
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    corners = 4 if kind in _TETRAHEDRA else 8
    return cell_quality(kind, x[index[cells[:, :corners]]])


def invalid_cells(dim: int, entities: list) -> str | None:
    """Why the meshed cells of dimension ``dim`` on ``entities`` of the current gmsh model
    cannot be a panel's mesh, in one line, or None: the Jacobian determinant at every node
    and the centre of each cell (gmsh's own, of any order). A solid's cells must have it
    positive (gmsh's node order): negative somewhere is an inverted cell, |det| <= 1e-10
    h^3 (h the cell's corner diagonal) a degenerate one of zero volume there. A surface's
    quadrangles (extruded by flexdyn, which turns each counter-clockwise about +x3) may
    have either sign, det(dx1, dx2 / du, dv), but one sign throughout: a change of sign
    inside is a folded cell, zero a degenerate one."""
    import gmsh

    counts, first = {"inverted": 0, "degenerate": 0}, {}
    total = 0
    for tag in entities:
        for kind in gmsh.model.mesh.getElementTypes(dim, tag):
            _, _, _, n, local, corners = gmsh.model.mesh.getElementProperties(kind)
            uvw = np.zeros((n + 1, 3))
            uvw[:n, :dim] = np.asarray(local).reshape(n, dim)
            uvw[n] = uvw[:corners].mean(axis=0)
            elements = gmsh.model.mesh.getElementsByType(kind, tag)[0]
            jac, det, x = gmsh.model.mesh.getJacobians(kind, uvw.ravel().tolist(), tag)
            det, x = _signed_det(dim, jac, det, n + 1), np.asarray(x).reshape(-1, n + 1, 3)
            h = np.linalg.norm(np.ptp(x[:, :corners], axis=1), axis=1)
            s = det / np.maximum(h, 1e-300)[:, None] ** dim
            if dim == 2:              # either orientation, one throughout
                s = s * np.where(np.abs(s.max(axis=1)) >= np.abs(s.min(axis=1)), 1, -1)[:, None]
            low = s.min(axis=1)
            total += len(low)
            for what, bad in (("inverted", low < -1e-10), ("degenerate", np.abs(low) <= 1e-10)):
                counts[what] += int(bad.sum())
                if bad.any() and what not in first:
                    i = int(np.argmax(bad))
                    first[what] = (int(elements[i]), x[i, n])
    if not first:
        return None
    what = {"inverted": "inverted (negative Jacobian determinant" if dim == 3 else
            "folded (the Jacobian determinant changes sign inside",
            "degenerate": "degenerate (zero " + ("volume" if dim == 3 else "area")}
    parts = [f"{counts[k]} of {total} cells are {what[k]}; the first, element {tag}, at "
             f"({', '.join(f'{v:.4g}' for v in c)}))" for k, (tag, c) in first.items()]
    return "; ".join(parts) + ": fix the mesh"


def _signed_det(dim: int, jac, det, points: int) -> np.ndarray:
    """(cells, points) Jacobian determinants: gmsh's signed one of a solid cell, the
    in-plane det(dx1, dx2 / du, dv) of a surface cell (gmsh's own is unsigned there)."""
    if dim == 3:
        return np.asarray(det).reshape(-1, points)
    J = np.asarray(jac).reshape(-1, points, 3, 3)        # by column: J[..., c, :] = dx/du_c
    return J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
