"""Stage 2: gmsh meshes of the panels (boxes of hexahedra), cached under ``meshes/``.

A panel is the box 0 <= x1 <= length, |x2| <= width/2, |x3| <= thickness/2 in its own
coordinates: a transfinite rectangle in (x1, x2), recombined into quadrilaterals and
extruded through the thickness in ``layers`` layers of hexahedra, of geometry order 1 or 2
(the displacement's degree, 1 to 4, is the function space's: ``modes.build_panel_model``). The
clamped face x1 = 0 is the physical surface ``CLAMPED_TAG``.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .output import atomic_path, mpi_world
from .scene import Panel

CLAMPED_TAG = 1
VOLUME_TAG = 1
MESH_DIR_ENV = "FLEXDYN_MESH_DIR"


@dataclass
class PanelMesh:
    """A panel's distributed DOLFINx mesh, in panel coordinates."""

    panel: str
    mesh: object
    facet_tags: object
    order: int
    path: Path
    key: str


def mesh_directory() -> Path:
    """Where meshes are written: ``$FLEXDYN_MESH_DIR`` or ``meshes/`` of the working tree."""
    env = os.environ.get(MESH_DIR_ENV)
    if env:
        return Path(env)
    return Path(__file__).resolve().parent.parent / "meshes"


def mesh_parameters(panel: Panel) -> dict:
    """Everything the mesh depends on (its cache key)."""
    m = panel.mesh
    return {"length": panel.length, "width": panel.width, "thickness": panel.thickness,
            "nx": m.nx, "ny": m.ny, "layers": m.layers, "order": m.geometry_order,
            "grading": m.grading, "version": 2}


def mesh_key(panel: Panel) -> str:
    blob = json.dumps(mesh_parameters(panel), sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def mesh_path(panel: Panel, directory: Path | None = None) -> Path:
    m = panel.mesh
    name = f"box-{m.nx}x{m.ny}x{m.layers}-g{m.geometry_order}-{mesh_key(panel)}.msh"
    return (directory or mesh_directory()) / name


def grading_growth(m) -> float:
    """The ratio of successive element lengths along x1 that makes the last over the first
    ``m.grading`` (``scene.MeshSpec``)."""
    return m.grading ** (1.0 / max(m.nx - 1, 1))


def _build_box(panel: Panel) -> None:
    """Build the panel box in the current gmsh model (built-in kernel)."""
    import gmsh

    L, W, H = panel.length, panel.width, panel.thickness
    m = panel.mesh
    geo = gmsh.model.geo
    p = [geo.addPoint(0, -W / 2, -H / 2), geo.addPoint(L, -W / 2, -H / 2),
         geo.addPoint(L, W / 2, -H / 2), geo.addPoint(0, W / 2, -H / 2)]
    lines = [geo.addLine(p[i], p[(i + 1) % 4]) for i in range(4)]
    loop = geo.addCurveLoop(lines)
    surface = geo.addPlaneSurface([loop])
    growth = grading_growth(m)
    for line, n, coef in zip(lines, (m.nx, m.ny, m.nx, m.ny), (growth, 1.0, 1 / growth, 1.0)):
        geo.mesh.setTransfiniteCurve(line, n + 1, "Progression", coef)
    geo.mesh.setTransfiniteSurface(surface)
    geo.mesh.setRecombine(2, surface)
    extruded = geo.extrude([(2, surface)], 0, 0, H, numElements=[m.layers], recombine=True)
    geo.synchronize()
    volume = [tag for dim, tag in extruded if dim == 3]
    eps = 1e-9 * max(L, W, H)
    clamped = gmsh.model.getEntitiesInBoundingBox(-eps, -W, -H, eps, W, H, dim=2)
    gmsh.model.addPhysicalGroup(3, volume, VOLUME_TAG)
    gmsh.model.addPhysicalGroup(2, [tag for _, tag in clamped], CLAMPED_TAG)
    gmsh.model.mesh.generate(3)
    gmsh.model.mesh.setOrder(m.geometry_order)


def write_mesh(panel: Panel, directory: Path | None = None, force: bool = False) -> Path:
    """Write the panel's mesh file (serial; reused if it exists unless ``force``)."""
    import gmsh

    path = mesh_path(panel, directory)
    if path.exists() and not force:
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    _start_gmsh()
    try:
        gmsh.model.add(panel.name)
        _build_box(panel)
        with atomic_path(path) as tmp:      # gmsh writes by name (format from the suffix)
            gmsh.write(str(tmp))
    finally:
        gmsh.finalize()
    return path


def _start_gmsh() -> None:
    import gmsh

    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.option.setNumber("General.NumThreads", 1)
    gmsh.option.setNumber("Mesh.SecondOrderIncomplete", 0)


def load_panel_mesh(panel: Panel, comm=None, directory: Path | None = None) -> PanelMesh:
    """The panel's distributed mesh (``comm``: default MPI.COMM_WORLD); rank 0 writes (or
    reuses) the ``.msh`` file and reads it."""
    import gmsh

    from . import compat

    comm = comm or mpi_world()
    path = None
    if comm.rank == 0:
        path = write_mesh(panel, directory)
        _start_gmsh()
        gmsh.open(str(path))
    path = comm.bcast(path, root=0)
    try:
        mesh, _, facet_tags = compat.mesh_from_gmsh(gmsh.model, comm, 0)
    finally:
        if comm.rank == 0:
            gmsh.finalize()
    return PanelMesh(panel=panel.name, mesh=mesh, facet_tags=facet_tags,
                     order=panel.mesh.order, path=Path(path), key=mesh_key(panel))


def mesh_text(m) -> str:
    """A panel's mesh (``scene.MeshSpec``) in words, as reports name it."""
    return (f"{m.nx} x {m.ny} x {m.layers} Q{m.order} {m.element}, geometry order "
            f"{m.geometry_order}, grading {m.grading:g}")


def element_lengths(panel: Panel) -> np.ndarray:
    """(nx,) element lengths along x1 of the box: a geometric progression from the clamp
    whose last over first is ``mesh.grading`` (``_build_box``)."""
    m = panel.mesh
    h = grading_growth(m) ** np.arange(m.nx)
    return panel.length * h / h.sum()


def element_aspect_ratio(panel: Panel) -> float:
    """Largest over smallest edge of the hexahedra."""
    m = panel.mesh
    h1 = element_lengths(panel)
    h = np.array([h1.max(), h1.min(), panel.width / m.ny, panel.thickness / m.layers])
    return float(h.max() / h.min())
