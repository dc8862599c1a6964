"""Truncated Taylor ("jet") arithmetic: a value and its first two derivatives along one
seeded direction, propagated exactly through the operations and functions of
:mod:`flexdyn.input.expr` (FORMULATION.md section 1: never finite differences)."""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np


class Jet(NamedTuple):
    """Value and first two derivatives along the seeded direction (arrays or scalars)."""

    f: np.ndarray
    d1: np.ndarray
    d2: np.ndarray


class Variables(NamedTuple):
    """The jets of ``t``, ``theta``, ``theta_dot`` (None: not given) and their common shape."""

    t: Jet
    theta: Jet | None
    theta_dot: Jet | None
    shape: tuple[int, ...]


def fixed(x: np.ndarray) -> Jet:
    """A variable held fixed: zero seed."""
    return Jet(x, np.zeros_like(x), np.zeros_like(x))


def seeded(x: np.ndarray) -> Jet:
    """The variable to differentiate with respect to: unit seed."""
    return Jet(x, np.ones_like(x), np.zeros_like(x))


def times(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Product in which an exact zero wins (``0 * inf = 0``): a zero derivative is structural."""
    return np.where((a == 0) | (b == 0), 0.0, a * b)


def constant_jet(c: float) -> Jet:
    return Jet(np.float64(c), np.float64(0.0), np.float64(0.0))


def _add(a: Jet, b: Jet) -> Jet:
    return Jet(a.f + b.f, a.d1 + b.d1, a.d2 + b.d2)


def _sub(a: Jet, b: Jet) -> Jet:
    return Jet(a.f - b.f, a.d1 - b.d1, a.d2 - b.d2)


def _mul(a: Jet, b: Jet) -> Jet:
    """Leibniz rule: (ab)'' = a''b + 2a'b' + ab''."""
    d1 = times(a.d1, b.f) + times(a.f, b.d1)
    d2 = times(a.d2, b.f) + 2.0 * times(a.d1, b.d1) + times(a.f, b.d2)
    return Jet(a.f * b.f, d1, d2)


def compose(g: Jet, f0: np.ndarray, f1: np.ndarray, f2: np.ndarray) -> Jet:
    """Chain rule for F(g) given F, F', F'' at g: F(g)'' = F''(g) g'^2 + F'(g) g''."""
    return Jet(f0, times(f1, g.d1), times(f2, g.d1 * g.d1) + times(f1, g.d2))


def _div(a: Jet, b: Jet) -> Jet:
    x = b.f
    return _mul(a, compose(b, 1.0 / x, -1.0 / (x * x), 2.0 / (x * x * x)))


def pow_constant(a: Jet, c: float) -> Jet:
    """``a**c`` for a constant exponent; exact for integer ``c`` and negative base."""
    x = a.f
    f1 = c * x ** (c - 1.0) if c != 0.0 else np.zeros_like(x)
    f2 = c * (c - 1.0) * x ** (c - 2.0) if c not in (0.0, 1.0) else np.zeros_like(x)
    return compose(a, x**c, f1, f2)


def _pow(a: Jet, b: Jet) -> Jet:
    """General ``a**b = exp(b log a)`` (real only for ``a > 0``)."""
    return _exp(_mul(b, _log(a)))


def _exp(g: Jet) -> Jet:
    v = np.exp(g.f)
    return compose(g, v, v, v)


def _log(g: Jet) -> Jet:
    x = g.f
    return compose(g, np.log(x), 1.0 / x, -1.0 / (x * x))


def _sin(g: Jet) -> Jet:
    s, c = np.sin(g.f), np.cos(g.f)
    return compose(g, s, c, -s)


def _cos(g: Jet) -> Jet:
    s, c = np.sin(g.f), np.cos(g.f)
    return compose(g, c, -s, -c)


def _tan(g: Jet) -> Jet:
    v = np.tan(g.f)
    sec2 = 1.0 + v * v
    return compose(g, v, sec2, 2.0 * v * sec2)


def _sqrt(g: Jet) -> Jet:
    r = np.sqrt(g.f)
    return compose(g, r, 0.5 / r, -0.25 / (r * r * r))


def _abs(g: Jet) -> Jet:
    s = np.where(g.f < 0, -1.0, 1.0)
    return Jet(s * g.f, s * g.d1, s * g.d2)


def select(mask: np.ndarray, a: Jet, b: Jet) -> Jet:
    """Elementwise branch choice: value and derivatives of ``a`` where ``mask``, else ``b``."""
    return Jet(*(np.where(mask, x, y) for x, y in zip(a, b)))


UNARY: dict[str, Callable[[Jet], Jet]] = {
    "sin": _sin, "cos": _cos, "tan": _tan, "exp": _exp, "log": _log, "sqrt": _sqrt,
    "abs": _abs,
}
BINARY: dict[str, Callable[[Jet, Jet], Jet]] = {
    "+": _add, "-": _sub, "*": _mul, "/": _div, "**": _pow,
}
COMPARE: dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    "<": np.less, "<=": np.less_equal, ">": np.greater, ">=": np.greater_equal,
    "==": np.equal, "!=": np.not_equal,
}
