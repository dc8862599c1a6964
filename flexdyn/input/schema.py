"""The scene-file schema as data: one source of truth for the loader and the reference.

Every key of a scene file (TOML) is a :class:`Key` in a :class:`Table`. The loader
(:mod:`flexdyn.input.scene`) validates against :data:`SCENE`; :mod:`flexdyn.input.reference`
renders the same description for the README. Rules that tie several keys together
(references between tables, exclusive motion forms) are stated in ``Table.rules`` and
enforced by the loader.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


# the methods of the finite-element linear solves (``--solver``; ``compat.linear_solver``)
SOLVER_METHODS = ("auto", "direct", "iterative")
# the panel formulations (``mesh.element``; ``forms.Quadrature``)
ELEMENTS = ("solid", "sri")
# a panel at least this many times wider than thick is a plate or strip: ``sri`` by default
PLATE_WIDTH_RATIO = 5.0
# an sri panel at least this wide for its length is a plate: its default grading towards
# the clamp (README, "Elements of thin panels")
PLATE_ASPECT = 0.2
PLATE_GRADING = 5.0

NAME_PATTERN = r"[A-Za-z_][A-Za-z0-9_-]*"
MAX_CELLS = 2_000_000
ROTATION_TOLERANCE = 1e-6
MONITOR_TOLERANCE = 1e-9

KIND_DOC = {
    "string": "string",
    "name": "string (a name)",
    "float": "number",
    "int": "integer",
    "vec3": "3 numbers",
    "axis": "3 numbers, non-zero",
    "rotation": "3x3 numbers",
    "inertia": "3x3 numbers (symmetric)",
    "expr": "expression",
    "expr3": "3 expressions",
    "state_expr": "expression (also of `theta`, `theta_dot`)",
    "points": "table of NAME = [x1, x2, x3]",
    "names": "string or array of strings",
    "table": "inline table",
    "tables": "tables [..NAME]",
    "items": "table of NAME = {...} (or sections [..NAME])",
}


@dataclass(frozen=True)
class Range:
    """An interval of allowed numbers; ``lo_open``/``hi_open`` exclude the bound."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False

    def contains(self, x: float) -> bool:
        """True if ``x`` lies in the interval."""
        above = x > self.lo if self.lo_open else x >= self.lo
        below = x < self.hi if self.hi_open else x <= self.hi
        return above and below

    def __str__(self) -> str:
        if self.hi == math.inf:
            return f"{'>' if self.lo_open else '>='} {self.lo:g}"
        left, right = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
        return f"in {left}{self.lo:g}, {self.hi:g}{right}"


POSITIVE = Range(0.0, lo_open=True)
# a panel's dimensions, m (larger ones overflow the meshes' and solvers' arithmetic)
SIZE = Range(0.0, 1e4, lo_open=True)
AT_LEAST_ONE = Range(1.0)


@dataclass(frozen=True)
class Key:
    """One key of a scene table.

    Parameters
    ----------
    name
        The TOML key.
    kind
        One of :data:`KIND_DOC`'s keys; decides the conversion in the loader.
    doc
        Meaning, with units.
    required
        Whether the key must be present.
    default
        Plain TOML-like default used when absent (``None``: no value).
    default_doc
        How to show the default when ``default`` cannot show it.
    bounds
        Allowed interval for numbers.
    choices
        Allowed values, if only a few are.
    table
        The sub-table for kinds ``table`` and ``tables``.
    """

    name: str
    kind: str
    doc: str
    required: bool = False
    default: object = None
    default_doc: str | None = None
    bounds: Range | None = None
    choices: tuple | None = None
    table: Table | None = None


@dataclass(frozen=True)
class Table:
    """A table of keys; ``title`` is its TOML header, ``rules`` its cross-key rules."""

    title: str
    keys: tuple[Key, ...]
    doc: str = ""
    rules: tuple[str, ...] = field(default_factory=tuple)

    def key(self, name: str) -> Key:
        """The key called ``name``."""
        return next(k for k in self.keys if k.name == name)

    def names(self) -> list[str]:
        """All key names, in order."""
        return [k.name for k in self.keys]


IDENTITY = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
ZEROS = [0.0, 0.0, 0.0]
ZERO_MATRIX = [ZEROS, ZEROS, ZEROS]
NON_NEGATIVE = Range(0.0)

MATERIAL = Table("[materials.NAME]", (
    Key("E", "float", "Young's modulus, Pa (a rigid limit is reached far below the bound; "
        "above it the stiffness overflows the solvers)", required=True,
        bounds=Range(0.0, 1e18, lo_open=True)),
    Key("nu", "float", "Poisson's ratio", required=True,
        bounds=Range(-1.0, 0.5, lo_open=True, hi_open=True)),
    Key("rho", "float", "density, kg/m^3 (a concentrated mass belongs to a frame's rigid "
        "body; above the bound the mass matrix overflows the solvers)", required=True,
        bounds=Range(0.0, 1e12, lo_open=True)),
), doc="An isotropic St Venant-Kirchhoff material.")

HINGE = Table("[frames.NAME].hinge", (
    Key("axis", "axis", "hinge axis in the frame's (child) coordinates; normalized on load",
        required=True),
    Key("rate", "expr", "hinge rate theta_dot(t), rad/s (theta(0) = 0)"),
    Key("angle", "expr", "hinge angle theta(t), rad"),
    Key("torque", "state_expr", "applied drive torque tau(t, theta, theta_dot), N m, about "
        "the axis; makes the hinge's motion follow from dynamics"),
    Key("theta0", "float", "initial angle, rad (torque hinges only)", default_doc="0"),
    Key("theta_dot0", "float", "initial rate, rad/s (torque hinges only)", default_doc="0"),
), doc="Rotation Rot(axis, theta(t)) after the fixed `rotation`: theta(t) prescribed "
    "(`rate`, `angle`), or following from the frame's dynamics under a drive `torque`.",
    rules=("exactly one of `rate`, `angle` and `torque`",
           "`theta0` and `theta_dot0` only with `torque`"))

FREE = Table("[frames.NAME].free", (
    Key("omega0", "vec3", "initial angular velocity, body components, rad/s", default=ZEROS),
    Key("velocity0", "vec3", "initial velocity of the frame's origin, body components, m/s",
        default=ZEROS),
    Key("torque", "expr3", "applied torque about the body's centre of mass, body components, "
        "N m", default=ZEROS),
    Key("force", "expr3", "applied force at the centre of mass, body components, N",
        default=ZEROS),
), doc="A free-floating root body: its six degrees of freedom (the origin's position and the "
    "attitude) follow from its dynamics under the applied `torque` and `force`, expressions "
    "of t, from the pose `origin`, `rotation` and the initial velocities `omega0`, "
    "`velocity0`.")

FRAME = Table("[frames.NAME]", (
    Key("parent", "name", "parent frame: \"ground\" or the name of a frame", default="ground"),
    Key("origin", "vec3", "origin in parent coordinates, m", default=ZEROS),
    Key("rotation", "rotation",
        "child-to-parent rotation at zero hinge angle (orthonormal, det +1)", default=IDENTITY),
    Key("hinge", "table", "rotation about a fixed axis, prescribed or torque-driven",
        table=HINGE),
    Key("omega", "expr3", "angular velocity, body components, rad/s (root frames only)"),
    Key("velocity", "expr3", "origin velocity, body components, m/s (root frames only)",
        default_doc="[0, 0, 0]"),
    Key("mass", "float", "rigid mass of the frame's own body (hub, arm), kg", default=0.0,
        bounds=NON_NEGATIVE),
    Key("center", "vec3", "its centre of mass, frame coordinates, m", default=ZEROS),
    Key("inertia", "inertia", "its inertia tensor about the centre of mass, frame components, "
        "kg m^2", default=ZERO_MATRIX, default_doc="zero"),
    Key("free", "table", "a free-floating body: its motion follows from dynamics (root "
        "frames only)", table=FREE),
), doc="A body frame whose motion relative to its parent is prescribed, or follows from "
    "dynamics (a dynamic frame): about a torque-driven hinge, or as a free-floating root "
    "body.", rules=(
    "at most one motion form: `hinge`, `omega`/`velocity`, or `free`; with none the frame "
    "is fixed to its parent",
    "`omega` and `velocity` only when `parent = \"ground\"`; either may be given alone "
    "(the other is then zero)",
    "a frame may not be called \"ground\"; the parent links may not form a cycle",
    "`mass`, `center` and `inertia` make the frame a rigid body: its inertia (and weight) "
    "count in the drive torques; `inertia` is symmetric with principal moments >= 0 that "
    "satisfy the triangle inequality",
    "`free` only when `parent = \"ground\"`, and not with `hinge`, `omega` or `velocity`; "
    "the frames below a free frame ride on it",
    "a dynamic frame (`hinge.torque` or `free`) needs `mass` > 0 and a positive-definite "
    "`inertia`; one dynamic frame per frame tree (the frames below one root frame)",
))

# a box panel's mesh when nx, ny are not given
BOX_NX, BOX_NY = 8, 4
# a drawn panel's element size when not given: this fraction of its largest in-plane extent
DRAWN_SIZE_FRACTION = 0.1

MESH = Table("[panels.NAME].mesh", (
    Key("nx", "int", "elements along the length x1 (boxes only)", bounds=AT_LEAST_ONE,
        default_doc=str(BOX_NX)),
    Key("ny", "int", "elements across the width x2 (boxes only)", bounds=AT_LEAST_ONE,
        default_doc=str(BOX_NY)),
    Key("size", "float", "target element size of a drawn panel (`geometry`), m; not with a "
        ".msh file, which is meshed as given", bounds=SIZE,
        default_doc=f"{DRAWN_SIZE_FRACTION:g} x the drawing's largest extent in x1, x2"),
    Key("layers", "int", "element layers through the thickness x3 (boxes and surface "
        "geometries)", default=1, bounds=AT_LEAST_ONE),
    Key("order", "int", "polynomial degree of the displacement", default=2,
        choices=(1, 2, 3, 4)),
    Key("geometry_order", "int", "polynomial degree of the hexahedra's geometry",
        choices=(1, 2), default_doc="min(order, 2)"),
    Key("element", "string", "formulation: `solid` (full Gauss integration) or `sri` "
        "(transverse shear E13, E23 on one Gauss point fewer per direction; README, "
        "\"Elements of thin panels\")", choices=ELEMENTS,
        default_doc=f"`sri` when width >= {PLATE_WIDTH_RATIO:g} thickness (a surface "
        "geometry: its smaller extent in x1, x2), else `solid` (and for a solid geometry)"),
    Key("grading", "float", "ratio of the longest to the shortest element along x1, "
        "lengths in geometric progression from the clamp (1: uniform; boxes only)",
        bounds=Range(1.0, 1e3), default_doc=f"{PLATE_GRADING:g} for an `sri` plate (width >= {PLATE_ASPECT:g} length), "
        "else 1"),
), doc="The panel's mesh: a structured box of hexahedra, or a drawing meshed by gmsh.",
    rules=(f"nx*ny*layers <= {MAX_CELLS} cells; for a drawing, its area / size^2 (per layer) "
           "or, solid, 8.5 volume / size^3 (regular tetrahedra) must not exceed it either",
           "`nx`, `ny` and `grading` only for boxes, `size` only with `geometry`"))

DAMPING = Table("[panels.NAME].damping", (
    Key("alpha", "float", "mass-proportional coefficient A, 1/s", default=0.0,
        bounds=NON_NEGATIVE),
    Key("beta", "float", "stiffness-proportional coefficient B, s", default=0.0,
        bounds=NON_NEGATIVE),
), doc="Rayleigh damping C = A M + B K_e, in every model; modal damping ratio "
    "zeta_i = A / (2 w_i) + B w_i / 2 (listed by `flexdyn modes --json`).")

MASS = Table("[panels.NAME].masses.NAME", (
    Key("at", "vec3", "the mass's point, panel coordinates, m (may lie outside the body: a "
        "tip mass on a bracket)", required=True),
    Key("mass", "float", "mass, kg", required=True, bounds=POSITIVE),
    Key("inertia", "inertia", "inertia tensor about `at`, panel axes, kg m^2 (turns with the "
        "region it is bonded to)", default=ZERO_MATRIX, default_doc="zero (a point mass)"),
    Key("radius", "float", "it is bonded to the body's cells within this distance of `at`, "
        "m (README, \"Point masses and applied loads\")", required=True, bounds=SIZE),
), doc="A rigid point mass carried by the panel: in its modes, in the inertia (moving-frame "
    "loads and gravity included) of every model, in the clamp loads and drive torques.",
    rules=("at least one cell of the body lies within `radius` of `at`",))

APPLIED = Table("[panels.NAME].applied.NAME", (
    Key("at", "vec3", "a point force's point, panel coordinates, m (in the body)"),
    Key("force", "expr3", "a point force, panel axes, N: 3 expressions of t"),
    Key("radius", "float", "a point force is spread over the cells within this distance of "
        "`at`, m", bounds=SIZE, default_doc="required with `at`"),
    Key("on", "string", "a load on a facet group: `tip` (x1 = length), `top`, `bottom` "
        "(x3 = +-thickness/2), `side_neg`, `side_pos` (x2 = -+width/2) of a box; a "
        "drawing's physical group of faces (of a surface drawing: of outline curves, their "
        "extruded faces), and `top`, `bottom` (x3 = +-thickness/2) of a surface drawing"),
    Key("traction", "expr3", "force per area on `on`, panel axes, N/m^2: 3 expressions of t"),
    Key("pressure", "expr", "pressure on `on`, N/m^2, along minus the undeformed outward "
        "normal (positive pushes on the face)"),
), doc="A dead applied load (fixed in the panel's axes; magnitudes functions of t), in every "
    "model, its static correction in the bases of `nl` and `kg`.",
    rules=("exactly one of: `at` with `force` (and `radius`); `on` with `traction`; `on` "
           "with `pressure`",
           "not on the clamp; `at` in the body, with a cell within `radius`",
           "a drawing's group `on` lies on the body's boundary (not between two of its "
           "parts) and shares no face with the clamp"))

PANEL = Table("[panels.NAME]", (
    Key("frame", "name", "the frame the panel is clamped to", required=True),
    Key("origin", "vec3", "the panel's origin in frame coordinates, m (a box's is the "
        "midpoint of its clamped edge; a drawing's, its coordinates' origin)", default=ZEROS),
    Key("rotation", "rotation", "panel-to-frame rotation (orthonormal, det +1)",
        default=IDENTITY),
    Key("length", "float", "a box's length along x1, m; clamped face at x1 = 0",
        bounds=SIZE, default_doc="required for a box"),
    Key("width", "float", "a box's width along x2 (centred), m", bounds=SIZE,
        default_doc="required for a box"),
    Key("thickness", "float", "thickness along x3 (centred), m: a box's, or the extrusion "
        "of a surface geometry (a solid geometry's is drawn)", bounds=SIZE,
        default_doc="required for a box and a surface geometry"),
    Key("geometry", "string", "the panel drawn in gmsh: a .geo, .msh, .step/.stp or .brep "
        "file, relative to the scene file, in the panel's coordinates (README, \"Panels drawn "
        "in gmsh\"); a surface in the plane x3 = 0 is extruded through -thickness/2 <= x3 "
        "<= thickness/2"),
    Key("clamp", "names", "with `geometry`: the physical group(s) held by the frame, faces "
        "of a solid or outline curves of a surface (their extruded faces)",
        default_doc="required with `geometry`"),
    Key("body", "string", "with `geometry`: the physical group of volumes (surfaces) that "
        "is the panel when the drawing has several", default_doc="every volume (surface) "
        "when it has zero or one groups"),
    Key("material", "name", "the name of a material", required=True),
    Key("mesh", "table", "mesh resolution", default={}, table=MESH),
    Key("monitors", "points", "monitored points in panel coordinates, m",
        default_doc="tip = [length, 0, 0]; a drawing: its body point farthest from the clamp"),
    Key("n_modes", "int", "number of modes of the reduced model", default=10,
        bounds=Range(1.0, 2000.0)),
    Key("damping", "table", "Rayleigh damping", default={}, table=DAMPING),
    Key("masses", "items", "point masses by name", default={}, table=MASS),
    Key("applied", "items", "applied loads by name (`loads` are the clamp loads of the "
        "outputs)", default={}, table=APPLIED),
), doc="A panel clamped to a frame: a rectangular box clamped at x1 = 0, or any shape "
    "drawn in gmsh (`geometry`) clamped at its `clamp` groups.", rules=(
    "a box has `length`, `width`, `thickness`; a drawing (`geometry`) has `clamp` and no "
    "`length` or `width`, and `thickness` exactly when it is a surface",
    "monitors lie in the panel: a box's in 0 <= x1 <= length, |x2| <= width/2, "
    "|x3| <= thickness/2; a drawing's in its body",
    "a drawn panel's `length` (the scale of the rules that use one: the range of the "
    "linearized models, \"at rest\", the default monitor) is the largest distance of a "
    "body point from the clamp",
))

SCENE = Table("top level", (
    Key("name", "string", "scene name", required=True),
    Key("description", "string", "free text", default=""),
    Key("t_end", "float", "end time, s", required=True, bounds=POSITIVE),
    Key("dt", "float", "time step, s", bounds=POSITIVE, default_doc="chosen by the solver"),
    Key("output_dt", "float", "output interval, s", bounds=POSITIVE,
        default_doc="every step"),
    Key("rtol", "float", "relative tolerance of error-controlled steps (``--rtol``; then "
        "dt sets the output grid and the first step)", bounds=POSITIVE,
        default_doc="fixed steps"),
    Key("rho_inf", "float", "generalized-alpha spectral radius at infinite frequency",
        default=0.9, bounds=Range(0.0, 1.0)),
    Key("gravity", "vec3", "gravitational acceleration, ground coordinates, m/s^2 (e.g. "
        "[0, 0, -9.81] for a ground test on a turntable)", default=ZEROS),
    Key("materials", "tables", "materials by name", default={}, table=MATERIAL),
    Key("frames", "tables", "body frames by name", default={}, table=FRAME),
    Key("panels", "tables", "flexible panels by name", required=True, table=PANEL),
), doc="A scene: materials, a tree of moving frames and the panels clamped to them.", rules=(
    f"names of materials, frames, panels and monitors match `{NAME_PATTERN}`",
    "at least one panel",
))


def _type_doc(key: Key) -> str:
    if key.kind in ("tables", "items"):
        return f"tables `{key.table.title}`"
    text = KIND_DOC[key.kind]
    if key.bounds is not None:
        text += f" {key.bounds}"
    if key.choices is not None:
        text += " in {" + ", ".join(str(c) for c in key.choices) + "}"
    return text


def _default_doc(key: Key) -> str:
    if key.required:
        return "required"
    if key.default_doc is not None:
        if key.default_doc.startswith("required"):
            return key.default_doc
        return f"default {key.default_doc}"
    if key.default is None:
        return "optional"
    if key.default == {}:
        return "optional (defaults below)" if key.kind == "table" else "optional"
    if key.default == IDENTITY:
        return "default identity"
    return f"default {_show(key.default)}"


def _show(value: object) -> str:
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(_show(x) for x in value) + "]"
    return f"{value:g}" if isinstance(value, float) else str(value)
