"""``flexdyn init NAME``: a commented template scene, generated from :mod:`flexdyn.input.schema`.

Every key of every table is written with its meaning, type and default taken from the
schema's :class:`~flexdyn.input.schema.Key` docs, so the template cannot drift from what the
loader accepts. Keys that exclude the example's choice (a frame's ``omega``/``velocity``
next to its ``hinge``, a hinge's ``angle`` next to its ``rate``, a panel drawn in gmsh,
``geometry``, ``clamp`` and ``mesh.size``, next to the box) are written commented out, with
a line saying what to swap (:data:`ALTERNATIVES`).
The example is a hub (a 20 kg disc, whose inertia counts in the drive torque) spun up
about its z axis with one lightly damped blade clamped at radius 0.2 m, set on edge (its
thin direction along the hub's y, so the spin-up bends it the soft way); it runs in seconds.
"""

from __future__ import annotations

import json
from pathlib import Path

from flexdyn.input import expr, schema
from flexdyn.errors import InputError
from flexdyn.input.schema import Key, Table


def example(name: str) -> dict:
    """Example values by dotted table path; ``None`` marks a key written commented out
    (the value after it is shown in the comment)."""
    identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    on_edge = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]  # panel x3 = hub y
    return {
        "": {"name": name, "description": "A hub spun up to 3 rad/s with one panel",
             "t_end": 4.0, "dt": (None, 0.002), "output_dt": 0.02, "rtol": (None, 1e-4),
             "rho_inf": 0.9,
             "gravity": (None, [0.0, 0.0, -9.81])},
        "materials.aluminium": {"E": 7.0e10, "nu": 0.33, "rho": 2700.0},
        "frames.hub": {"parent": "ground", "origin": [0.0, 0.0, 0.0], "rotation": identity,
                       "omega": (None, [0, 0, "spinup(3, 2)"]), "velocity": (None, [0, 0, 0]),
                       "mass": 20.0, "center": [0.0, 0.0, 0.0],
                       "inertia": [[0.2, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.4]]},
        "frames.hub.hinge": {"axis": [0.0, 0.0, 1.0], "rate": "spinup(3, 2)",
                             "angle": (None, "0.5*t**2"),
                             "torque": (None, "-40*(theta - ramp(0.5, 2)) - 30*theta_dot")},
        "frames.hub.free": (None, {"omega0": [0.0, 0.0, 0.1], "velocity0": [0.0, 0.0, 0.0],
                                   "torque": ["0", "0", "where(t < 1, 0.5, 0)"],
                                   "force": [0, 0, 0]}),
        "panels.blade": {"frame": "hub", "origin": [0.2, 0.0, 0.0], "rotation": on_edge,
                         "length": 1.0, "width": 0.1, "thickness": 0.005,
                         "material": "aluminium", "n_modes": 6,
                         "geometry": (None, "blade.geo"), "clamp": (None, "root")},
        "panels.blade.mesh": {"nx": 8, "ny": 2, "layers": 1, "order": 2, "size": (None, 0.05)},
        "panels.blade.damping": {"alpha": 0.0, "beta": 0.001},
        "panels.blade.monitors": {"tip": [1.0, 0.0, 0.0], "mid": [0.5, 0.0, 0.0]},
    }


# (table path, key) -> the line written above a commented-out alternative
ALTERNATIVES = {
    ("panels.blade", "geometry"): "a panel drawn in gmsh instead of the box: uncomment geometry "
    "and clamp, delete length and width, keep the monitors in the drawing (README, \"Panels "
    "drawn in gmsh\")",
    ("frames.hub.hinge", "torque"): "a hinge driven by a torque instead (its angle follows "
    "from the dynamics: delete rate; README, \"A carrier that answers back\")",
    ("panels.blade.mesh", "size"): "a drawn panel's mesh: size instead of nx, ny and grading "
    "(check and converge refine it by halving size; compare --meshes size=S1,S2 sets it)",
}


def _toml(value) -> str:
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value) if 1e-3 <= abs(value) < 1e6 or value == 0 else f"{value:.6g}"
    return str(value)


def _key_comment(key: Key) -> str:
    return f"{key.doc}; {schema._type_doc(key)}; {schema._default_doc(key)}"


def _table_lines(table: Table, path: str, examples: dict) -> list[str]:
    """Header comments, then the table's own keys, then its sub-tables."""
    values = examples[path]
    lines = []
    if table.doc:
        lines.append(f"# {table.doc}")
    lines += [f"# rule: {rule}" for rule in table.rules]
    if path:
        lines.append(f"[{path}]")
    subtables = []
    for key in table.keys:
        if key.kind in ("table", "tables", "points"):
            subtables.append(key)
            continue
        value = values.get(key.name)
        if (path, key.name) in ALTERNATIVES:
            lines.append(f"# {ALTERNATIVES[path, key.name]}:")
        if isinstance(value, tuple):  # commented out: an alternative to the example's choice
            lines.append(f"# {key.name} = {_toml(value[1])}    # {_key_comment(key)}")
        elif value is None:           # no example value: the default stands, documented
            lines.append(f"# {key.name} =    # {_key_comment(key)}")
        else:
            lines.append(f"{key.name} = {_toml(value)}    # {_key_comment(key)}")
    for key in subtables:
        lines.append("")
        lines += _subtable_lines(key, path, examples)
    return lines


def _subtable_lines(key: Key, path: str, examples: dict) -> list[str]:
    here = f"{path}.{key.name}" if path else key.name
    lines = [f"# --- {key.name}: {_key_comment(key)}"]
    if key.kind == "points":
        return lines + [f"[{here}]"] + [f"{k} = {_toml(v)}" for k, v in examples[here].items()]
    if key.kind == "table" and isinstance(examples[here], tuple):   # an alternative form:
        inner = _table_lines(key.table, here, {**examples, here: examples[here][1]})
        return lines + [line if line.startswith("#") else f"# {line}" for line in inner]
    if key.kind == "table":
        return lines + _table_lines(key.table, here, examples)
    names = [p for p in examples if p.startswith(here + ".") and p.count(".") == here.count(".") + 1]
    for child in names:
        lines += _table_lines(key.table, child, examples) + [""]
    return lines[:-1]


def template_text(name: str) -> str:
    """The commented template scene called ``name`` (TOML)."""
    header = [
        f"# {name}: a flexdyn scene (written by `flexdyn init`). Every key is shown with its",
        "# meaning, type and default; delete what you do not need. Check it with",
        f"#   flexdyn check {name}.toml",
        f"# and run it with  flexdyn run {name}.toml --model kg --fields ; then",
        f"#   flexdyn render results/{name}-kg --out motion.gif",
        "# Expressions: a number or a string in t (s) with + - * / **, pi, e and",
        "# " + ", ".join(expr.FUNCTIONS) + "; spinup(Omega, T) rises smoothly to Omega at T.",
        "",
    ]
    return "\n".join(header + _table_lines(schema.SCENE, "", example(name))) + "\n"


def write_template(name: str) -> Path:
    """Write ``NAME.toml`` (``NAME`` may carry a directory); never overwrites (InputError)."""
    path = Path(name if name.endswith(".toml") else f"{name}.toml")
    stem = path.name[:-len(".toml")]
    if not stem:
        raise InputError("NAME", "empty scene name")
    text = template_text(stem)
    try:
        with open(path, "x") as fh:
            fh.write(text)
    except FileExistsError:
        raise InputError(str(path), "already exists; not overwritten (choose another NAME "
                         "or remove the file)") from None
    except OSError as exc:
        raise InputError(str(path), f"cannot write ({exc.strerror or exc})") from None
    return path
