"""A panel's drawing file (``geometry = "FILE"``): the kinds flexdyn reads, its content's
digest (the mesh cache key, with the files a .geo merges or includes), and opening it in
gmsh (STEP/BREP in metres), in the one gmsh session of every mesh (``start_gmsh``), for
:mod:`flexdyn.input.drawing` and :mod:`flexdyn.fem.drawn`; and the physical groups every
panel mesh file has: one volume group ``VOLUME_TAG`` (the body) and facet groups that do not
overlap, ``CLAMPED_TAG`` (held by the frame) and for an extruded surface drawing ``TOP_TAG``
and ``BOTTOM_TAG`` (the faces x3 = +-t/2; a drawn panel's loads name them).
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

GEOMETRY_SUFFIXES = (".geo", ".msh", ".step", ".stp", ".brep")
CAD_SUFFIXES = (".step", ".stp", ".brep")
# what a .geo reads from other files: Merge "f"; Include "f"; ShapeFromFile("f")
_REFERENCE = re.compile(r'\b(?:Merge|Include|ShapeFromFile)\s*\(?\s*"([^"]+)"')

CLAMPED_TAG = 1
VOLUME_TAG = 1
TOP_TAG = 2
BOTTOM_TAG = 3


def start_gmsh() -> None:
    """Initialize gmsh as every mesh is written and read: quiet, one thread, complete
    second-order cells (27-node hexahedra)."""
    import gmsh

    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.option.setNumber("General.NumThreads", 1)
    gmsh.option.setNumber("Mesh.SecondOrderIncomplete", 0)




class GeometryError(ValueError):
    """A problem with a drawn panel: ``key`` is the panel key at fault (``geometry``,
    ``clamp``, ``body``, ``thickness``, ``mesh.size``, ``monitors.NAME``), ``reason`` one line."""

    def __init__(self, key: str, reason: str):
        self.key, self.reason = key, reason
        super().__init__(f"{key}: {reason}")


def file_digest(path: Path) -> str:
    """sha256 of a drawing's content (the mesh cache key of a drawn panel); for a .geo also
    of every file it ``Merge``s, ``Include``s or reads by ``ShapeFromFile`` (relative to it,
    as gmsh resolves them; a missing one by its name), so that a .geo naming the groups of
    a STEP or BREP file is meshed again when that file changes."""
    digest = hashlib.sha256()
    _feed(digest, Path(path), set())
    return digest.hexdigest()


def _feed(digest, path: Path, seen: set) -> None:
    path = path.resolve()
    if path in seen:
        return
    seen.add(path)
    data = path.read_bytes()
    digest.update(data)
    if path.suffix.lower() != ".geo":
        return
    for name in _REFERENCE.findall(data.decode(errors="replace")):
        digest.update(name.encode())
        if (path.parent / name).is_file():
            _feed(digest, path.parent / name, seen)


def gmsh_error(exc: Exception) -> str:
    text = " ".join(str(exc).split())
    return text[:200] or type(exc).__name__


def open_drawing(path: Path) -> None:
    """Open ``path`` in a started gmsh (STEP/BREP in metres: ``Geometry.OCCTargetUnit``).
    A STEP or BREP file holds no physical groups (gmsh 4.8 imports none from either): the
    clamp cannot be named in it, and the error says how to name it in a .geo instead."""
    import gmsh

    gmsh.option.setString("Geometry.OCCTargetUnit", "M")
    try:
        gmsh.open(str(path))
    except Exception as exc:     # gmsh raises plain Exceptions with its last error
        raise GeometryError("geometry", f"gmsh cannot read {path.name}: {gmsh_error(exc)}") \
            from None
    if path.suffix.lower() in CAD_SUFFIXES and not gmsh.model.getPhysicalGroups():
        dim = max((d for d, _ in gmsh.model.getEntities()), default=3)
        what = "Surface" if dim == 3 else "Curve"
        count = len(gmsh.model.getEntities(max(dim - 1, 0)))
        raise GeometryError("clamp", f"{path.name} holds no physical groups (STEP and BREP "
                            "files carry none): name them in a .geo that merges it, e.g. "
                            f"SetFactory(\"OpenCASCADE\"); Merge \"{path.name}\"; Physical "
                            f"{what}(\"root\") = {{...}}; (it has {count} {what.lower()}s: gmsh's "
                            "GUI shows their numbers)")
