"""Scene values: the conversion of single TOML values by their schema kind, and the generic
validation of a table against :mod:`flexdyn.input.schema` (:func:`check_table`). Split from
:mod:`flexdyn.input.scene`, which builds the scene's data objects from the checked values.
"""

from __future__ import annotations

import math
import re
from typing import Any, Callable

import numpy as np

from flexdyn.input import expr, schema
from flexdyn.errors import InputError
from flexdyn.input.expr import Expr
from flexdyn.input.schema import Key, Table
from flexdyn.input.loc import Loc, _did_you_mean, _frozen, _got, _length


# --- conversion of single values ------------------------------------------------------


def _string(value: Any, key: Key, loc: Loc) -> str:
    if not isinstance(value, str):
        raise loc.error(f"expected a string, {_got(value)}")
    if key.choices is not None and value not in key.choices:
        raise loc.error(f"must be one of {', '.join(key.choices)}, got {value!r}")
    return value


def _valid_name(value: Any, loc: Loc) -> str:
    if not isinstance(value, str):
        raise loc.error(f"expected a name (a string), {_got(value)}")
    if not re.fullmatch(schema.NAME_PATTERN, value):
        raise loc.error(f"invalid name {value!r} (letters, digits, '_', '-'; not first digit)")
    return value


def _name(value: Any, key: Key, loc: Loc) -> str:
    return _valid_name(value, loc)


def _number(value: Any, loc: Loc) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise loc.error(f"expected a number, {_got(value)}")
    try:
        number = float(value)
    except OverflowError:
        raise loc.error("number too large") from None
    if not math.isfinite(number):
        raise loc.error(f"expected a finite number, got {number}")
    return number


def _check_bounds(number: float, key: Key, loc: Loc) -> None:
    if key.bounds is not None and not key.bounds.contains(number):
        raise loc.error(f"must be {key.bounds}, got {number:g}")
    if key.choices is not None and number not in key.choices:
        raise loc.error(f"must be one of {', '.join(map(str, key.choices))}, got {number:g}")


def _float(value: Any, key: Key, loc: Loc) -> float:
    number = _number(value, loc)
    _check_bounds(number, key, loc)
    return number


def _int(value: Any, key: Key, loc: Loc) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise loc.error(f"expected an integer, {_got(value)}")
    _check_bounds(value, key, loc)
    return value


def _numbers(value: Any, count: int, loc: Loc) -> np.ndarray:
    if not isinstance(value, list) or len(value) != count:
        raise loc.error(f"expected an array of {count} numbers, {_got(value)}{_length(value)}")
    return np.array([_number(x, loc.index(i)) for i, x in enumerate(value)])


def _vec3(value: Any, key: Key, loc: Loc) -> np.ndarray:
    return _frozen(_numbers(value, 3, loc))


def _axis(value: Any, key: Key, loc: Loc) -> np.ndarray:
    axis = _numbers(value, 3, loc)
    norm = float(np.linalg.norm(axis))
    if not (norm > 0 and math.isfinite(norm)):
        raise loc.error("axis must be non-zero")
    return _frozen(axis / norm)


def _rotation(value: Any, key: Key, loc: Loc) -> np.ndarray:
    if not isinstance(value, list) or len(value) != 3:
        raise loc.error(f"expected a 3x3 array (3 rows of 3 numbers), {_got(value)}")
    matrix = np.array([_numbers(row, 3, loc.index(i)) for i, row in enumerate(value)])
    deviation = float(np.max(np.abs(matrix.T @ matrix - np.eye(3))))
    det = float(np.linalg.det(matrix))
    tol = schema.ROTATION_TOLERANCE
    if deviation > tol or abs(det - 1.0) > tol:
        raise loc.error(f"not a rotation matrix (orthonormal with det +1 within {tol:g}): "
                        f"max |R^T R - I| = {deviation:.3g}, det = {det:.6g}")
    return _frozen(matrix)


def _inertia(value: Any, key: Key, loc: Loc) -> np.ndarray:
    """A rigid body's inertia tensor: symmetric, principal moments >= 0 obeying the
    triangle inequality I1 + I2 >= I3 (within a relative 1e-9)."""
    if not isinstance(value, list) or len(value) != 3:
        raise loc.error(f"expected a 3x3 array (3 rows of 3 numbers), {_got(value)}")
    matrix = np.array([_numbers(row, 3, loc.index(i)) for i, row in enumerate(value)])
    scale = float(np.abs(matrix).max())
    tol = 1e-9 * scale
    if np.abs(matrix - matrix.T).max() > tol:
        raise loc.error("inertia tensor is not symmetric")
    moments = np.linalg.eigvalsh(matrix)
    if moments[0] < -tol or moments[0] + moments[1] < moments[2] - tol:
        raise loc.error("not the inertia of a rigid body: principal moments "
                        f"{', '.join(f'{m:.4g}' for m in moments)} must be >= 0 and satisfy "
                        "I1 + I2 >= I3")
    return _frozen(matrix)


def _expr(value: Any, key: Key, loc: Loc, state: bool = False) -> Expr:
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise loc.error(f"expected a number or an expression string, {_got(value)}")
    try:
        return expr.parse(value, str(loc), state)
    except InputError as err:
        raise loc.error(err.reason) from None


def _state_expr(value: Any, key: Key, loc: Loc) -> Expr:
    """An expression that may also use the hinge state ``theta``, ``theta_dot``."""
    return _expr(value, key, loc, state=True)


def _expr3(value: Any, key: Key, loc: Loc) -> tuple[Expr, Expr, Expr]:
    if not isinstance(value, list) or len(value) != 3:
        raise loc.error(f"expected an array of 3 expressions, {_got(value)}{_length(value)}")
    x, y, z = (_expr(v, key, loc.index(i)) for i, v in enumerate(value))
    return x, y, z


def _points(value: Any, key: Key, loc: Loc) -> dict[str, np.ndarray]:
    if not isinstance(value, dict):
        raise loc.error(f"expected a table of NAME = [x1, x2, x3], {_got(value)}")
    if not value:
        raise loc.error("no monitors given (omit the key for the default tip monitor)")
    return {_valid_name(name, loc.child(name)): _vec3(point, key, loc.child(name))
            for name, point in value.items()}


def _names(value: Any, key: Key, loc: Loc) -> tuple[str, ...]:
    """A string or an array of strings (physical group names), as a tuple."""
    items = [value] if isinstance(value, str) else value
    if not isinstance(items, list) or not all(isinstance(v, str) for v in items):
        raise loc.error(f"expected a string or an array of strings, {_got(value)}")
    return tuple(items)


_CONVERTERS: dict[str, Callable[[Any, Key, Loc], Any]] = {
    "string": _string, "name": _name, "float": _float, "int": _int, "vec3": _vec3,
    "axis": _axis, "rotation": _rotation, "inertia": _inertia, "expr": _expr, "expr3": _expr3,
    "state_expr": _state_expr, "points": _points, "names": _names,
}


# --- generic table validation ---------------------------------------------------------


def _check_unknown(data: dict, table: Table, loc: Loc) -> None:
    for name in data:
        if name not in table.names():
            more = _did_you_mean(name, table.names(), "allowed")
            raise loc.child(name).error(f"unknown key {name!r}{more}")


def check_table(data: Any, table: Table, loc: Loc) -> dict[str, Any]:
    """Validate ``data`` against ``table``: converted values, defaults filled, absent is None."""
    if not isinstance(data, dict):
        raise loc.error(f"expected a table, {_got(data)}")
    _check_unknown(data, table, loc)
    values = {}
    for key in table.keys:
        if key.name in data:
            values[key.name] = _convert(data[key.name], key, loc.child(key.name))
        elif key.required:
            raise loc.child(key.name).error(f"missing required key '{key.name}'")
        else:
            values[key.name] = (None if key.default is None
                                else _convert(key.default, key, loc.child(key.name)))
    return values


def _check_named_tables(data: Any, table: Table, loc: Loc) -> dict[str, dict[str, Any]]:
    if not isinstance(data, dict):
        raise loc.error(f"expected tables [{loc.dotted}.NAME], {_got(data)}")
    return {_valid_name(name, loc.child(name)):
            check_table(entry, table, loc.child(name)) for name, entry in data.items()}


def _convert(value: Any, key: Key, loc: Loc) -> Any:
    if key.kind == "table":
        return check_table(value, key.table, loc)
    if key.kind in ("tables", "items"):      # items: a panel's masses and loads by name
        return _check_named_tables(value, key.table, loc)
    return _CONVERTERS[key.kind](value, key, loc)
