"""Stage 2: gmsh meshes of the panels, cached under ``meshes/``.

A box panel is 0 <= x1 <= length, |x2| <= width/2, |x3| <= thickness/2 in its own
coordinates: a transfinite rectangle in (x1, x2), recombined into quadrilaterals and
extruded through the thickness in ``layers`` layers of hexahedra, of geometry order 1 or 2
(the displacement's degree, 1 to 4, is the function space's: ``modes.build_panel_model``). The
clamped face x1 = 0 is the physical surface ``CLAMPED_TAG``.

A drawn panel (``geometry = "FILE"``: .geo, .msh, .step/.stp, .brep) is meshed from its
drawing: a surface in the plane x3 = 0 in quadrangles, extruded here to |x3| <= thickness/2
in layers of hexahedra; a solid as drawn (tetrahedra, or hexahedra where it recombines).
Its clamp (physical groups of faces, or of outline curves for a surface) becomes
``CLAMPED_TAG`` (:mod:`flexdyn.fem.drawn`). Either mesh file is keyed by a hash of
everything it depends on (:func:`mesh_parameters`, the one cache rule) and written
atomically; the physical groups and the gmsh session are :mod:`flexdyn.fem.mesh_file`'s.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from flexdyn.errors import InputError
from flexdyn.fem.drawn import GeometryError, build_drawn
from flexdyn.fem.mesh_file import CellQuality, file_cell_quality
from flexdyn.input.drawing_file import CLAMPED_TAG, VOLUME_TAG, start_gmsh
from flexdyn.output import atomic_path, mpi_world
from flexdyn.input.scene import Panel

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
    return Path(__file__).resolve().parents[2] / "meshes"      # flexdyn/fem/mesh.py -> ./meshes


def mesh_parameters(panel: Panel) -> dict:
    """Everything the mesh depends on (its cache key): for a drawn panel the drawing's
    content (sha256), its groups and the mesh options."""
    m = panel.mesh
    g = panel.geometry
    if g is not None:
        return {"geometry": g.digest, "suffix": g.path.suffix.lower(), "clamp": list(g.clamp),
                "body": g.body, "thickness": panel.thickness if g.kind == "surface" else None,
                "size": m.size, "layers": m.layers if g.kind == "surface" else None,
                "order": m.geometry_order, "version": 2}
    return {"length": panel.length, "width": panel.width, "thickness": panel.thickness,
            "nx": m.nx, "ny": m.ny, "layers": m.layers, "order": m.geometry_order,
            "grading": m.grading, "version": 2}


def mesh_key(panel: Panel) -> str:
    blob = json.dumps(mesh_parameters(panel), sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def mesh_path(panel: Panel, directory: Path | None = None) -> Path:
    m = panel.mesh
    if panel.geometry is not None:
        stem = re.sub(r"[^A-Za-z0-9_-]", "_", panel.geometry.path.stem)[:40]
        name = f"geo-{stem}-g{m.geometry_order}-{mesh_key(panel)}.msh"
    else:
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
    """Write the panel's mesh file (serial; reused if it exists unless ``force``). A
    drawing gmsh cannot mesh into cells DOLFINx takes is an InputError naming the scene
    file and the key; nothing is left in the mesh directory then."""
    import gmsh

    path = mesh_path(panel, directory)
    if path.exists() and not force:
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    start_gmsh()
    try:
        if panel.geometry is not None:
            try:
                build_drawn(panel)
            except GeometryError as err:
                raise InputError(f"{panel.geometry.where}.{err.key}", err.reason) from None
        else:
            gmsh.model.add(panel.name)
            _build_box(panel)
        with atomic_path(path) as tmp:      # gmsh writes by name (format from the suffix)
            gmsh.write(str(tmp))
    finally:
        gmsh.finalize()
    return path


def load_panel_mesh(panel: Panel, comm=None, directory: Path | None = None) -> PanelMesh:
    """The panel's distributed mesh (``comm``: default MPI.COMM_WORLD); rank 0 writes (or
    reuses) the ``.msh`` file and reads it."""
    import gmsh

    from flexdyn.fem import compat

    comm = comm or mpi_world()
    path, failure = None, None
    if comm.rank == 0:
        try:
            path = write_mesh(panel, directory)
        except InputError as err:           # every rank raises it, none waits
            failure = (err.where, err.reason)
        else:
            start_gmsh()
            gmsh.open(str(path))
    path, failure = comm.bcast((path, failure), root=0)
    if failure is not None:
        raise InputError(*failure)
    try:
        mesh, _, facet_tags = compat.mesh_from_gmsh(gmsh.model, comm, 0)
    finally:
        if comm.rank == 0:
            gmsh.finalize()
    return PanelMesh(panel=panel.name, mesh=mesh, facet_tags=facet_tags,
                     order=panel.mesh.order, path=Path(path), key=mesh_key(panel))


def mesh_text(m) -> str:
    """A panel's mesh (``scene.MeshSpec``) in words, as reports name it."""
    if m.nx is None:        # a drawn panel
        return (f"size {m.size:g}, {m.layers} layer(s), Q{m.order} {m.element}, geometry "
                f"order {m.geometry_order}" if m.size is not None else
                f"as drawn, Q{m.order} {m.element}, geometry order {m.geometry_order}")
    return (f"{m.nx} x {m.ny} x {m.layers} Q{m.order} {m.element}, geometry order "
            f"{m.geometry_order}, grading {m.grading:g}")


def element_lengths(panel: Panel) -> np.ndarray:
    """(nx,) element lengths along x1 of the box: a geometric progression from the clamp
    whose last over first is ``mesh.grading`` (``_build_box``)."""
    m = panel.mesh
    h = grading_growth(m) ** np.arange(m.nx)
    return panel.length * h / h.sum()


def element_quality(panel: Panel) -> CellQuality:
    """The shape of the panel's cells (:class:`~flexdyn.fem.mesh_file.CellQuality`). A box's
    from its dimensions: rectangular hexahedra (scaled Jacobian 1), aspect ratio the
    largest over the smallest element edge of the whole box. A drawing's from its mesh file
    (written if missing): every cell's corners."""
    if panel.geometry is not None:
        return file_cell_quality(write_mesh(panel))
    m = panel.mesh
    h1 = element_lengths(panel)
    h = np.array([h1.max(), h1.min(), panel.width / m.ny, panel.thickness / m.layers])
    return CellQuality(m.nx * m.ny * m.layers, float(h.max() / h.min()), 1.0)


def refinement(panel: Panel, factor: int) -> dict:
    """The mesh keys that refine the panel's mesh ``factor`` times in the plane, layers and
    orders kept: a box's ``nx`` and ``ny`` times ``factor``, a drawing's target ``size``
    over it (the one rule of ``check``, ``converge`` and ``compare --meshes``). A drawing
    given as a .msh file is meshed as given: ValueError saying so."""
    m = panel.mesh
    if panel.geometry is None:
        return {"nx": int(m.nx * factor), "ny": int(m.ny * factor)}
    if m.size is None:
        raise ValueError(f"panel {panel.name} is the mesh file {panel.geometry.path.name}, "
                         "meshed as given: flexdyn cannot refine it (give its drawing, .geo, "
                         ".step or .brep, with mesh.size)")
    return {"size": m.size / factor}


def refined(panel: Panel, factor: int = 2) -> Panel:
    """The panel on its mesh refined ``factor`` times (:func:`refinement`)."""
    return replace(panel, mesh=replace(panel.mesh, **refinement(panel, factor)))


def refinement_text(keys: dict) -> str:
    """``20 x 12`` (a box's nx, ny) or ``size 0.05`` (a drawing's): :func:`refinement`'s keys."""
    return f"size {keys['size']:g}" if "size" in keys else f"{keys['nx']} x {keys['ny']}"
