"""An expression's tree (:mod:`flexdyn.input.expr`) written as a postfix program of numbers,
for a compiled loop to evaluate (``models.hinge_loop``: a driven hinge's torque
tau(t, theta, theta_dot) with its exact partials, a panel's applied-load functions of t).

A program is ``(code, numbers)``: ``code`` an int64 array of (opcode, argument) pairs,
``numbers`` the constants the CONST and POWC opcodes name by index. Evaluated on a stack,
it computes what the tree computes (the same operations in the same order: ``a / b`` as
``a * (1 / b)``, ``a ** b`` as ``exp(b log a)``, a constant power as ``a ** c``), so its
value equals :meth:`Expr.state_value`'s and its derivatives :meth:`Expr.partials`'s to
rounding (``tests/test_hinge_loop.py``). A chained comparison ``a < b < c`` is
``(a < b) * (b < c)``.
"""

from __future__ import annotations

import numpy as np

from flexdyn.input import expr as E

(CONST, TIME, THETA, THETA_DOT, ADD, SUB, MUL, DIV, POW, POWC, NEG, SIN, COS, TAN, EXP, LOG,
 SQRT, ABS, COMPARE, WHERE, MIN, MAX) = range(22)
_BINARY = {"+": ADD, "-": SUB, "*": MUL, "/": DIV, "**": POW}
_UNARY = {"sin": SIN, "cos": COS, "tan": TAN, "exp": EXP, "log": LOG, "sqrt": SQRT, "abs": ABS}
COMPARISONS = ("<", "<=", ">", ">=", "==", "!=")   # COMPARE's argument, by index


class _Writer:
    def __init__(self):
        self.code, self.numbers = [], []

    def op(self, opcode: int, argument: int = 0) -> None:
        self.code += [opcode, argument]

    def number(self, value: float) -> int:
        self.numbers.append(float(value))
        return len(self.numbers) - 1

    def node(self, n) -> None:
        """Append the program of node n (its operands first)."""
        if isinstance(n, E.Const):
            self.op(CONST, self.number(n.value))
        elif isinstance(n, E.Time):
            self.op(TIME)
        elif isinstance(n, E.State):
            self.op(THETA if n.name == "theta" else THETA_DOT)
        elif isinstance(n, E.Chain):
            self.node(n.first)
            for name, operand in n.steps:
                if name == "**" and isinstance(operand, E.Const):
                    self.op(POWC, self.number(operand.value))
                else:
                    self.node(operand)
                    self.op(_BINARY[name])
        elif isinstance(n, E.Negate):
            self.node(n.arg)
            self.op(NEG)
        elif isinstance(n, E.Function):
            self.node(n.arg)
            self.op(_UNARY[n.name])
        else:
            self._branching(n)

    def _branching(self, n) -> None:
        if isinstance(n, E.Compare):
            for k, (name, left, right) in enumerate(zip(n.ops, n.operands, n.operands[1:])):
                self.node(left)
                self.node(right)
                self.op(COMPARE, COMPARISONS.index(name))
                if k:
                    self.op(MUL)
        elif isinstance(n, E.Where):
            self.node(n.cond)
            self.node(n.a)
            self.node(n.b)
            self.op(WHERE)
        elif isinstance(n, E.Extremum):
            self.node(n.args[0])
            for other in n.args[1:]:
                self.node(other)
                self.op(MIN if n.name == "min" else MAX)
        else:  # pragma: no cover - every node type of expr is above
            raise TypeError(f"no program for node {type(n).__name__}")


def program(expression: E.Expr) -> tuple[np.ndarray, np.ndarray]:
    """(code, numbers) of an expression (module docstring)."""
    w = _Writer()
    w.node(expression.root)
    return np.array(w.code, dtype=np.int64), np.array(w.numbers + [0.0], dtype=float)


def depth(code: np.ndarray) -> int:
    """The largest stack a program needs."""
    size = top = 0
    for opcode in code[::2]:
        if opcode in (CONST, TIME, THETA, THETA_DOT):
            top += 1
        elif opcode == WHERE:
            top -= 2
        elif opcode in (ADD, SUB, MUL, DIV, POW, COMPARE, MIN, MAX):
            top -= 1
        size = max(size, top)
    return size
