"""The scene-file reference of the README, rendered from :mod:`flexdyn.input.schema` (every
table's keys with type, default and meaning) and the expression language's names from
:mod:`flexdyn.input.expr`; ``tests/test_readme.py`` keeps the README equal to it.
"""

from __future__ import annotations

from flexdyn.input import expr
from flexdyn.input.schema import SCENE, Table, _default_doc, _type_doc


def _table_markdown(table: Table) -> list[str]:
    lines = [f"### `{table.title}`", "", table.doc, "",
             "| key | type | required/default | meaning |", "|---|---|---|---|"]
    lines += [f"| `{k.name}` | {_type_doc(k)} | {_default_doc(k)} | {k.doc} |"
              for k in table.keys]
    if table.rules:
        lines += [""] + [f"- {rule}" for rule in table.rules]
    return lines + [""]


def _tables(table: Table) -> list[Table]:
    """``table`` and its sub-tables, depth first."""
    found = [table]
    for key in table.keys:
        if key.table is not None:
            found += _tables(key.table)
    return found


def _expression_markdown() -> list[str]:
    return [
        "### Expressions", "",
        "A number, or a string in `t` (time, s) with " + ", ".join(
            f"`{n}`" for n in expr.NAMES[1:]) + ", `+ - * / **`, comparisons "
        "(1 if true, else 0) and the functions " + ", ".join(
            f"`{f}`" for f in expr.FUNCTIONS) + ". `where(c, a, b)` is `a` where `c` is "
        "non-zero, else `b`; `spinup(Omega, T)` is (Omega/T)(t - T/(2 pi) sin(2 pi t/T)) "
        "for t < T and Omega afterwards; `ramp(a, T)` is a t/T for t < T and a afterwards. "
        "A hinge's `torque` may also use " + " and ".join(
            f"`{n}`" for n in expr.STATE_NAMES) + ", the hinge's angle (rad) and rate "
        "(rad/s), e.g. `\"-400*(theta - ramp(0.5, 20)) - 900*theta_dot\"`. "
        "Expressions are parsed, never executed; their derivatives are exact.", "",
    ]


def reference_markdown() -> str:
    """Markdown reference of every scene key (one table per scene table)."""
    lines = ["## Scene file reference", ""]
    for table in _tables(SCENE):
        lines += _table_markdown(table)
    return "\n".join(lines + _expression_markdown())
