"""What every panel mesh file is, box or drawing: its physical groups, the gmsh session it is
written in, and the shape of its cells read back from it.

A mesh file holds one volume group ``VOLUME_TAG`` (the body) and facet groups that do not
overlap: ``CLAMPED_TAG`` (held by the frame), and for an extruded surface drawing
``TOP_TAG`` and ``BOTTOM_TAG`` (the faces x3 = +-t/2).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

CLAMPED_TAG = 1
VOLUME_TAG = 1
TOP_TAG = 2
BOTTOM_TAG = 3

# corner edges and, per corner, its three neighbours in right-handed order (gmsh's node
# order of tetrahedra and hexahedra; higher-order cells start with the same corners)
_TET_EDGES = [(0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3)]
_HEX_EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4),
              (0, 4), (1, 5), (2, 6), (3, 7)]
_TET_CORNERS = [(0, 1, 2, 3), (1, 2, 0, 3), (2, 0, 1, 3), (3, 0, 2, 1)]
_HEX_CORNERS = [(0, 1, 3, 4), (1, 2, 0, 5), (2, 3, 1, 6), (3, 0, 2, 7),
                (4, 7, 5, 0), (5, 4, 6, 1), (6, 5, 7, 2), (7, 6, 4, 3)]
_TETRAHEDRA = (4, 11)      # gmsh types of 4- and 10-node tetrahedra (else hexahedra 5, 12)


def start_gmsh() -> None:
    """Initialize gmsh as every mesh is written and read: quiet, one thread, complete
    second-order cells (27-node hexahedra)."""
    import gmsh

    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.option.setNumber("General.NumThreads", 1)
    gmsh.option.setNumber("Mesh.SecondOrderIncomplete", 0)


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
