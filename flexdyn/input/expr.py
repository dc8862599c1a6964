"""Expressions of ``t`` and a driven hinge's state: parsed into a tree, never executed.

Motion profiles (hinge rates and angles, body angular velocities) are given in the scene
file as numbers or as strings such as ``"spinup(4, 15)"`` or ``"0.1*sin(2*pi*t/40)"``.
A string is parsed with :mod:`ast` and translated, through a strict whitelist, into a small
tree of node objects; nothing is ever passed to ``eval``/``exec``. The tree is evaluated
vectorized over numpy arrays in truncated Taylor ("jet") arithmetic, so derivatives are
exact (FORMULATION.md section 1: never finite differences).

Every node evaluates at a :class:`Variables`: the jets of ``t``, ``theta`` and
``theta_dot``, whose first-derivative parts are the seed of the direction to
differentiate in. :meth:`Expr.derivatives` seeds ``t`` (first and second time
derivatives); :meth:`Expr.partials` seeds ``theta``, then ``theta_dot`` (exact partial
derivatives; ``t`` held fixed).

Grammar: numbers, the names ``t``, ``pi``, ``e``; in a hinge's ``torque`` (``parse(...,
state=True)``) also ``theta`` and ``theta_dot``, the hinge's angle (rad) and rate (rad/s);
``+ - * / **``; unary ``+ -``;
parentheses; comparisons ``< <= > >= == !=`` (value 1.0 if true, else 0.0; chains such as
``0 < t < 1`` allowed); and the functions

- ``sin cos tan exp log sqrt abs`` (one argument), ``min max`` (two or more);
- ``where(cond, a, b)``: ``a`` where ``cond`` is non-zero, else ``b`` (value and
  derivatives both from the selected branch);
- ``spinup(Omega, T)``: ``(Omega/T) (t - (T/(2 pi)) sin(2 pi t/T))`` for ``t < T``,
  ``Omega`` afterwards (Kane, Ryan & Banerjee 1987);
- ``ramp(a, T)``: ``a t/T`` for ``t < T``, ``a`` afterwards.

At a switching point (``t = T`` exactly, ``a == b`` in ``min``/``max``, ``x = 0`` in
``abs``) the value and derivatives are those of one branch: the ``t >= T`` branch for
``spinup``/``ramp``, the first argument for ``min``/``max``, ``+x`` for ``abs``.
"""

from __future__ import annotations

import ast
import difflib
import math
import warnings
from typing import Callable

import numpy as np

from flexdyn.errors import InputError
from flexdyn.input.jets import (BINARY, COMPARE, UNARY, Jet, Variables, constant_jet, fixed,
                                pow_constant, seeded, select)

MAX_LENGTH = 10_000
MAX_DEPTH = 100
NAMES = ("t", "pi", "e")
STATE_NAMES = ("theta", "theta_dot")
UNARY_FUNCTIONS = ("sin", "cos", "tan", "exp", "log", "sqrt", "abs")
FUNCTIONS = UNARY_FUNCTIONS + ("min", "max", "where", "spinup", "ramp")


# --- expression tree ------------------------------------------------------------------


class Node:
    """A node of the expression tree; ``jet(at)`` evaluates it with two derivatives.

    ``varies`` is False only for a node that involves none of ``t``, ``theta``, ``theta_dot``
    (the builder folds such subtrees into constants).
    """

    varies: bool = True

    def jet(self, at: Variables) -> Jet:  # pragma: no cover - abstract
        raise NotImplementedError

    def at_point(self, x: tuple) -> np.float64:  # pragma: no cover - abstract
        """The value alone at one point x = (t, theta, theta_dot) (numpy float64 scalars):
        the jet's value, computed as the jet computes it, without its derivatives."""
        raise NotImplementedError


class Const(Node):
    """A number."""

    varies = False

    def __init__(self, value: float):
        self.value = float(value)

    def jet(self, at: Variables) -> Jet:
        return constant_jet(self.value)

    def at_point(self, x: tuple) -> np.float64:
        return np.float64(self.value)


class Time(Node):
    """The variable ``t``."""

    def jet(self, at: Variables) -> Jet:
        return at.t

    def at_point(self, x: tuple) -> np.float64:
        return x[0]


class State(Node):
    """The driven hinge's angle ``theta`` or rate ``theta_dot``."""

    def __init__(self, name: str):
        self.name = name

    def jet(self, at: Variables) -> Jet:
        return getattr(at, self.name)

    def at_point(self, x: tuple) -> np.float64:
        return x[1] if self.name == "theta" else x[2]


class Chain(Node):
    """Binary operators folded left: ``((first op1 x1) op2 x2) ...``."""

    def __init__(self, first: Node, steps: tuple[tuple[str, Node], ...]):
        self.first, self.steps = first, steps
        self.varies = first.varies or any(n.varies for _, n in steps)

    def jet(self, at: Variables) -> Jet:
        acc = self.first.jet(at)
        for op, node in self.steps:
            if op == "**" and isinstance(node, Const):
                acc = pow_constant(acc, node.value)
            else:
                acc = BINARY[op](acc, node.jet(at))
        return acc

    def at_point(self, x: tuple) -> np.float64:
        acc = self.first.at_point(x)
        for op, node in self.steps:
            if op == "**" and isinstance(node, Const):
                acc = acc ** node.value
            else:
                acc = SCALAR_BINARY[op](acc, node.at_point(x))
        return acc


class Negate(Node):
    """Unary minus."""

    def __init__(self, arg: Node):
        self.arg = arg
        self.varies = arg.varies

    def jet(self, at: Variables) -> Jet:
        return Jet(*(-x for x in self.arg.jet(at)))

    def at_point(self, x: tuple) -> np.float64:
        return -self.arg.at_point(x)


class Function(Node):
    """A one-argument function: ``sin cos tan exp log sqrt abs``."""

    def __init__(self, name: str, arg: Node):
        self.name, self.arg = name, arg
        self.varies = arg.varies

    def jet(self, at: Variables) -> Jet:
        return UNARY[self.name](self.arg.jet(at))

    def at_point(self, x: tuple) -> np.float64:
        return SCALAR_UNARY[self.name](self.arg.at_point(x))


class Compare(Node):
    """A (chained) comparison, 1.0 where true and 0.0 elsewhere, zero derivatives."""

    def __init__(self, operands: tuple[Node, ...], ops: tuple[str, ...]):
        self.operands, self.ops = operands, ops
        self.varies = any(n.varies for n in operands)

    def jet(self, at: Variables) -> Jet:
        values = [n.jet(at).f for n in self.operands]
        truth = np.ones(at.shape, dtype=bool)
        for op, left, right in zip(self.ops, values, values[1:]):
            truth = truth & COMPARE[op](left, right)
        value = truth.astype(float)
        return Jet(value, np.zeros_like(value), np.zeros_like(value))

    def at_point(self, x: tuple) -> np.float64:
        values = [n.at_point(x) for n in self.operands]
        truth = all(COMPARE[op](left, right)
                    for op, left, right in zip(self.ops, values, values[1:]))
        return np.float64(1.0 if truth else 0.0)


class Where(Node):
    """``where(cond, a, b)``: branch ``a`` where ``cond != 0``, else ``b``."""

    def __init__(self, cond: Node, a: Node, b: Node):
        self.cond, self.a, self.b = cond, a, b
        self.varies = cond.varies or a.varies or b.varies

    def jet(self, at: Variables) -> Jet:
        return select(self.cond.jet(at).f != 0, self.a.jet(at), self.b.jet(at))

    def at_point(self, x: tuple) -> np.float64:
        return self.a.at_point(x) if self.cond.at_point(x) != 0 else self.b.at_point(x)


class Extremum(Node):
    """``min``/``max`` of two or more arguments; ties go to the earlier argument."""

    def __init__(self, name: str, args: tuple[Node, ...]):
        self.name, self.args = name, args
        self.varies = any(n.varies for n in args)

    def jet(self, at: Variables) -> Jet:
        better = np.less_equal if self.name == "min" else np.greater_equal
        acc = self.args[0].jet(at)
        for node in self.args[1:]:
            other = node.jet(at)
            acc = select(better(acc.f, other.f), acc, other)
        return acc

    def at_point(self, x: tuple) -> np.float64:
        better = np.less_equal if self.name == "min" else np.greater_equal
        acc = self.args[0].at_point(x)
        for node in self.args[1:]:
            other = node.at_point(x)
            acc = acc if better(acc, other) else other
        return acc


# the values of the jets' operations (``jets.BINARY``, ``jets.UNARY``), computed alike
SCALAR_BINARY: dict[str, Callable] = {
    "+": lambda a, b: a + b, "-": lambda a, b: a - b, "*": lambda a, b: a * b,
    "/": lambda a, b: a * (1.0 / b), "**": lambda a, b: np.exp(b * np.log(a)),
}
SCALAR_UNARY: dict[str, Callable] = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "exp": np.exp, "log": np.log,
    "sqrt": np.sqrt, "abs": lambda v: np.where(v < 0, -1.0, 1.0) * v,
}


def _binary(op: str, a: Node, b: Node) -> Node:
    return Chain(a, ((op, b),))


def spinup_node(omega: Node, period: Node) -> Node:
    """Spin-up profile: ``(Omega/T)(t - T/(2 pi) sin(2 pi t/T))`` for ``t < T``, else ``Omega``.

    At ``t = T`` exactly the ``t >= T`` branch (``Omega``, zero derivatives) is used.
    """
    t, two_pi = Time(), Const(2.0 * math.pi)
    phase = _binary("/", _binary("*", two_pi, t), period)
    lag = _binary("*", _binary("/", period, two_pi), Function("sin", phase))
    rising = _binary("*", _binary("/", omega, period), _binary("-", t, lag))
    return Where(Compare((t, period), ("<",)), rising, omega)


def ramp_node(level: Node, period: Node) -> Node:
    """Linear ramp ``a t/T`` for ``t < T``, else ``a`` (the ``t >= T`` branch at ``t = T``)."""
    t = Time()
    rising = _binary("/", _binary("*", level, t), period)
    return Where(Compare((t, period), ("<",)), rising, level)


# --- public interface -----------------------------------------------------------------


Arrays = tuple[np.ndarray, np.ndarray, np.ndarray]


class Expr:
    """A parsed expression of time ``t`` (and of ``theta``, ``theta_dot`` if ``uses_state``).

    Attributes
    ----------
    text
        The source as written (numbers as ``str(x)``).
    uses_state
        Whether it involves the hinge state ``theta`` or ``theta_dot``.
    """

    def __init__(self, text: str, root: Node, uses_state: bool = False):
        self.text = text
        self.uses_state = uses_state
        self._root = root

    @property
    def root(self) -> Node:
        """The tree (``expr_program`` writes it for the compiled loops)."""
        return self._root

    def derivatives(self, t: np.ndarray | float) -> Arrays:
        """Exact ``(f, df/dt, d2f/dt2)`` at ``t``, float arrays of the shape of ``t``.

        NaN or inf results are returned as they are (callers check them). An expression
        of the hinge state has no time derivatives of its own: ValueError.
        """
        if self.uses_state:
            raise ValueError(f"{self.text!r} involves theta or theta_dot: use partials()")
        t = np.asarray(t, dtype=float)
        return self._evaluate(Variables(seeded(t), None, None, t.shape))

    def partials(self, t: np.ndarray | float, theta: np.ndarray | float,
                 theta_dot: np.ndarray | float) -> Arrays:
        """Exact ``(f, df/dtheta, df/dtheta_dot)``, float arrays of the inputs' common shape.

        NaN or inf results are returned as they are (callers check them).
        """
        t, theta, theta_dot = np.broadcast_arrays(
            *(np.asarray(x, dtype=float) for x in (t, theta, theta_dot)))
        f, d_theta, _ = self._evaluate(
            Variables(fixed(t), seeded(theta), fixed(theta_dot), t.shape))
        _, d_theta_dot, _ = self._evaluate(
            Variables(fixed(t), fixed(theta), seeded(theta_dot), t.shape))
        return f, d_theta, d_theta_dot

    def state_value(self, t: np.ndarray | float, theta: np.ndarray | float,
                    theta_dot: np.ndarray | float) -> np.ndarray:
        """The value alone of :meth:`partials` (one evaluation; at one point, by the
        nodes' scalar ``at_point``: ~50x cheaper than a jet of 0-d arrays)."""
        if np.ndim(t) == np.ndim(theta) == np.ndim(theta_dot) == 0:
            with np.errstate(all="ignore"):
                x = tuple(np.float64(v) for v in (t, theta, theta_dot))
                return np.asarray(self._root.at_point(x), dtype=float)
        t, theta, theta_dot = np.broadcast_arrays(
            *(np.asarray(x, dtype=float) for x in (t, theta, theta_dot)))
        return self._evaluate(Variables(fixed(t), fixed(theta), fixed(theta_dot),
                                        t.shape))[0]

    def _evaluate(self, at: Variables) -> Arrays:
        """The jet of the tree at ``at`` as float arrays of ``at.shape``."""
        with np.errstate(all="ignore"):
            jet = self._root.jet(at)
        f, d1, d2 = (np.array(np.broadcast_to(x, at.shape), dtype=float) for x in jet)
        return f, d1, d2

    def value(self, t: np.ndarray | float) -> np.ndarray:
        """Value at ``t``, a float array of the shape of ``t``."""
        if np.ndim(t) == 0 and not self.uses_state:
            return self.state_value(t, 0.0, 0.0)
        return self.derivatives(t)[0]

    def is_constant(self) -> bool:
        """True if the expression involves none of ``t``, ``theta``, ``theta_dot``."""
        return not self._root.varies

    def is_identically_zero(self, t0: float, t1: float) -> bool:
        """True if ``|f| < 1e-300`` on ``[t0, t1]`` (2001 samples incl. ends, unless constant)."""
        samples = np.array([t0]) if self.is_constant() else np.linspace(t0, t1, 2001)
        return bool(np.all(np.abs(self.value(samples)) < 1e-300))

    def __repr__(self) -> str:
        return f"Expr({self.text!r})"


def constant(x: float) -> Expr:
    """The constant expression ``x``."""
    return Expr(str(x), Const(x))


def parse(source: str | int | float, where: str, state: bool = False) -> Expr:
    """Parse a number or an expression string of ``t``.

    Parameters
    ----------
    source
        A TOML number, or a string in the grammar of this module's docstring.
    where
        ``"FILE: KEY"`` for error messages.
    state
        Whether ``theta`` and ``theta_dot`` may be used (a hinge's ``torque`` only).

    Raises
    ------
    InputError
        For anything outside the grammar, naming the offending construct.
    """
    if isinstance(source, bool) or not isinstance(source, (int, float, str)):
        raise InputError(where, f"expected a number or an expression string, got "
                                f"{type(source).__name__}")
    if not isinstance(source, str):
        return Expr(str(source), Const(_finite_number(source, where)))
    tree = _parse_ast(source, where)
    builder = _Builder(where, state)
    root = builder.build(tree.body)
    return Expr(source.strip(), root, builder.uses_state)


def _finite_number(x: int | float, where: str) -> float:
    try:
        value = float(x)
    except OverflowError:
        raise InputError(where, "number too large") from None
    if not math.isfinite(value):
        raise InputError(where, f"number must be finite, got {value}")
    return value


def _bracket_depth(source: str) -> int:
    depth = deepest = 0
    for ch in source:
        if ch in "([{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in ")]}":
            depth -= 1
    return deepest


def _parse_ast(source: str, where: str) -> ast.Expression:
    """Length and nesting checks, then :func:`ast.parse` (mode ``"eval"``), errors as InputError."""
    if len(source) > MAX_LENGTH:
        raise InputError(where, f"expression longer than {MAX_LENGTH} characters")
    if _bracket_depth(source) > MAX_DEPTH:
        raise InputError(where, f"expression nested deeper than {MAX_DEPTH} levels")
    if not source.strip():
        raise InputError(where, "empty expression")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return ast.parse(source.strip(), mode="eval")
    except SyntaxError as err:
        raise InputError(where, f"invalid expression {_short(source)}: {err.msg}") from None
    except (RecursionError, MemoryError):
        raise InputError(where, "expression too deeply nested") from None
    except ValueError as err:
        raise InputError(where, f"invalid expression {_short(source)}: {err}") from None


def _short(source: str, limit: int = 60) -> str:
    text = source if len(source) <= limit else source[:limit] + "..."
    return repr(text)


_OPERATORS = {
    ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**",
    ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!=",
}
_OPERATOR_SYMBOLS = {
    ast.Mod: "%", ast.FloorDiv: "//", ast.MatMult: "@", ast.BitAnd: "&", ast.BitOr: "|",
    ast.BitXor: "^", ast.LShift: "<<", ast.RShift: ">>", ast.Not: "not", ast.Invert: "~",
    ast.Is: "is", ast.IsNot: "is not", ast.In: "in", ast.NotIn: "not in",
}
_FORBIDDEN = {
    ast.Attribute: "attribute access", ast.Subscript: "subscripts", ast.Slice: "slices",
    ast.Lambda: "lambda", ast.ListComp: "comprehensions", ast.SetComp: "comprehensions",
    ast.DictComp: "comprehensions", ast.GeneratorExp: "comprehensions",
    ast.BoolOp: "'and'/'or' (use where(...) or products of comparisons)",
    ast.IfExp: "'a if c else b' (use where(c, a, b))", ast.NamedExpr: "assignment ':='",
    ast.Starred: "starred arguments", ast.List: "lists", ast.Tuple: "tuples",
    ast.Set: "sets", ast.Dict: "dicts", ast.JoinedStr: "f-strings",
    ast.FormattedValue: "f-strings", ast.Await: "await", ast.Yield: "yield",
    ast.YieldFrom: "yield",
}
_AT_ZERO = Variables(seeded(np.float64(0.0)), None, None, ())


class _Builder:
    """Translates a whitelisted :mod:`ast` tree into :class:`Node` objects."""

    def __init__(self, where: str, state: bool):
        self.where = where
        self.names = NAMES + STATE_NAMES if state else NAMES
        self.uses_state = False
        self.depth = 0
        self.handlers: dict[type, Callable[[ast.AST], Node]] = {
            ast.Constant: self._constant, ast.Name: self._name, ast.BinOp: self._binop,
            ast.UnaryOp: self._unaryop, ast.Compare: self._compare, ast.Call: self._call,
        }

    def fail(self, reason: str) -> InputError:
        return InputError(self.where, reason)

    def build(self, node: ast.AST) -> Node:
        """Build one node, folding subtrees that involve no variable into constants."""
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise self.fail(f"expression nested deeper than {MAX_DEPTH} levels")
        handler = self.handlers.get(type(node))
        if handler is None:
            raise self.fail(f"forbidden syntax: {_FORBIDDEN.get(type(node), type(node).__name__)}")
        built = handler(node)
        self.depth -= 1
        if built.varies or isinstance(built, Const):
            return built
        with np.errstate(all="ignore"):
            return Const(float(built.jet(_AT_ZERO).f))

    def _operator(self, op: ast.AST) -> str:
        if type(op) in _OPERATORS:
            return _OPERATORS[type(op)]
        symbol = _OPERATOR_SYMBOLS.get(type(op), type(op).__name__)
        raise self.fail(f"forbidden operator '{symbol}'")

    def _constant(self, node: ast.Constant) -> Node:
        value = node.value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            kind = {bool: "booleans", str: "strings", bytes: "bytes", complex: "complex numbers"}
            raise self.fail(f"forbidden syntax: {kind.get(type(value), type(value).__name__)}")
        return Const(_finite_number(value, self.where))

    def _name(self, node: ast.Name) -> Node:
        if node.id == "t":
            return Time()
        if node.id in ("pi", "e"):
            return Const(math.pi if node.id == "pi" else math.e)
        if node.id in STATE_NAMES:
            return self._state(node.id)
        if node.id in FUNCTIONS:
            raise self.fail(f"'{node.id}' is a function: call it as {node.id}(...)")
        raise self.fail(f"unknown name {node.id!r} in expression{self._suggest(node.id)} "
                        f"({self._allowed()})")

    def _state(self, name: str) -> Node:
        if name not in self.names:
            raise self.fail(f"'{name}' may be used only in a hinge's `torque` (the state of "
                            "a torque-driven hinge)")
        self.uses_state = True
        return State(name)

    def _allowed(self) -> str:
        return "allowed: " + ", ".join(self.names + FUNCTIONS)

    def _suggest(self, name: str) -> str:
        match = difflib.get_close_matches(name, self.names + FUNCTIONS, n=1)
        return f" (did you mean '{match[0]}'?)" if match else ""

    def _binop(self, node: ast.BinOp) -> Node:
        steps = []
        while isinstance(node, ast.BinOp):
            steps.append((self._operator(node.op), node.right))
            node = node.left
        first = self.build(node)
        return Chain(first, tuple((op, self.build(right)) for op, right in reversed(steps)))

    def _unaryop(self, node: ast.UnaryOp) -> Node:
        negative = False
        while isinstance(node, ast.UnaryOp):
            if not isinstance(node.op, (ast.UAdd, ast.USub)):
                self._operator(node.op)
            negative ^= isinstance(node.op, ast.USub)
            node = node.operand
        arg = self.build(node)
        return Negate(arg) if negative else arg

    def _compare(self, node: ast.Compare) -> Node:
        ops = tuple(self._operator(op) for op in node.ops)
        operands = tuple(self.build(n) for n in (node.left, *node.comparators))
        return Compare(operands, ops)

    def _call(self, node: ast.Call) -> Node:
        name = self._function_name(node)
        if node.keywords:
            raise self.fail(f"forbidden syntax: keyword arguments in {name}(...)")
        args = tuple(self.build(arg) for arg in node.args)
        self._check_arity(name, len(args))
        if name in UNARY_FUNCTIONS:
            return Function(name, args[0])
        if name in ("min", "max"):
            return Extremum(name, args)
        if name == "where":
            return Where(*args)
        self._check_period(name, args[1])
        return spinup_node(*args) if name == "spinup" else ramp_node(*args)

    def _function_name(self, node: ast.Call) -> str:
        func = node.func
        if not isinstance(func, ast.Name):
            reason = _FORBIDDEN.get(type(func), "calls of anything but a named function")
            raise self.fail(f"forbidden syntax: {reason}")
        if func.id not in FUNCTIONS:
            if func.id in NAMES + STATE_NAMES:
                raise self.fail(f"'{func.id}' is not a function")
            raise self.fail(f"unknown function {func.id!r}{self._suggest(func.id)} "
                            f"({self._allowed()})")
        return func.id

    def _check_arity(self, name: str, count: int) -> None:
        expected = {"min": 2, "max": 2, "where": 3, "spinup": 2, "ramp": 2}.get(name, 1)
        at_least = name in ("min", "max")
        if count < expected or (count != expected and not at_least):
            wanted = f"at least {expected}" if at_least else str(expected)
            raise self.fail(f"{name}(...) takes {wanted} argument(s), got {count}")

    def _check_period(self, name: str, period: Node) -> None:
        if isinstance(period, Const) and not (math.isfinite(period.value) and period.value > 0):
            raise self.fail(f"{name}(..., T) needs a finite T > 0, got T = {period.value:g}")

