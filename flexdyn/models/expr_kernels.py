"""Expression programs (``input.expr_program``) evaluated compiled: the value of an
expression of t, theta and theta_dot and its exact partials in theta and theta_dot, by the
rules of ``input.jets`` in dual numbers to first order (a division by zero gives inf or NaN
as in numpy: the callers check). The compiled loops' torques and applied-load functions
(``models.hinge_loop``); ``tests/test_hinge_loop.py`` holds them equal to
:meth:`Expr.partials`.
"""

from __future__ import annotations

import math

import numpy as np

from flexdyn.input import expr_program as ep
from flexdyn.timestep.jit import float_kernel


@float_kernel
def _times(a, b):
    """a b with an exact zero winning (``jets.times``: a zero derivative is structural)."""
    return 0.0 if a == 0.0 or b == 0.0 else a * b


@float_kernel
def _chain(S, k, f, f1):
    """The top of the stack becomes F(g): value f, derivatives F'(g) g' (f1 = F'(g))."""
    S[k, 0], S[k, 1], S[k, 2] = f, _times(f1, S[k, 1]), _times(f1, S[k, 2])


@float_kernel
def _unary(op, S, k):
    x = S[k, 0]
    if op == ep.NEG:
        S[k, 0], S[k, 1], S[k, 2] = -x, -S[k, 1], -S[k, 2]
    elif op == ep.SIN:
        _chain(S, k, math.sin(x), math.cos(x))
    elif op == ep.COS:
        _chain(S, k, math.cos(x), -math.sin(x))
    elif op == ep.TAN:
        v = math.tan(x)
        _chain(S, k, v, 1.0 + v * v)
    elif op == ep.EXP:
        v = math.exp(x)
        _chain(S, k, v, v)
    elif op == ep.LOG:
        _chain(S, k, math.log(x) if x > 0 else (-math.inf if x == 0 else math.nan), 1.0 / x)
    elif op == ep.SQRT:
        r = math.sqrt(x) if x >= 0 else math.nan
        _chain(S, k, r, 0.5 / r if r != 0 else math.inf)
    else:                                        # ABS
        s = -1.0 if x < 0 else 1.0
        S[k, 0], S[k, 1], S[k, 2] = s * x, s * S[k, 1], s * S[k, 2]


@float_kernel
def _binary(op, S, k):
    """S[k] = S[k] op S[k + 1] (op: ADD, SUB, MUL, DIV, POW, MIN or MAX)."""
    a, da1, da2, b, db1, db2 = S[k, 0], S[k, 1], S[k, 2], S[k + 1, 0], S[k + 1, 1], S[k + 1, 2]
    if op == ep.ADD:
        S[k, 0], S[k, 1], S[k, 2] = a + b, da1 + db1, da2 + db2
    elif op == ep.SUB:
        S[k, 0], S[k, 1], S[k, 2] = a - b, da1 - db1, da2 - db2
    elif op == ep.MUL:
        S[k, 0] = a * b
        S[k, 1], S[k, 2] = _times(da1, b) + _times(a, db1), _times(da2, b) + _times(a, db2)
    elif op == ep.DIV:                            # a * (1 / b)
        r = 1.0 / b
        i1, i2 = _times(-r * r, db1), _times(-r * r, db2)
        S[k, 0], S[k, 1], S[k, 2] = a * r, _times(da1, r) + _times(a, i1), \
            _times(da2, r) + _times(a, i2)
    elif op == ep.POW:                            # exp(b log a)
        la = math.log(a) if a > 0 else (-math.inf if a == 0 else math.nan)
        g1 = _times(db1, la) + _times(b, _times(1.0 / a, da1))
        g2 = _times(db2, la) + _times(b, _times(1.0 / a, da2))
        v = math.exp(b * la)
        S[k, 0], S[k, 1], S[k, 2] = v, _times(v, g1), _times(v, g2)
    elif not (a <= b if op == ep.MIN else a >= b):     # MIN, MAX: ties keep the first
        S[k, 0], S[k, 1], S[k, 2] = b, db1, db2


@float_kernel
def _compare(which, a, b):
    if which == 0:
        return a < b
    if which == 1:
        return a <= b
    if which == 2:
        return a > b
    if which == 3:
        return a >= b
    if which == 4:
        return a == b
    return a != b


@float_kernel
def program_value(code, start, stop, numbers, t, th, thd, S, out):
    """out = (f, df/dtheta, df/dtheta_dot) of the program code[start:stop] (``expr_program``)
    at (t, theta, theta_dot); S a (depth, 3) stack."""
    k = -1
    for c in range(start, stop, 2):
        op, arg = code[c], code[c + 1]
        if op <= ep.THETA_DOT:
            k += 1
            S[k, 0], S[k, 1], S[k, 2] = numbers[arg], 0.0, 0.0
            if op == ep.TIME:
                S[k, 0] = t
            elif op == ep.THETA:
                S[k, 0], S[k, 1] = th, 1.0
            elif op == ep.THETA_DOT:
                S[k, 0], S[k, 2] = thd, 1.0
        elif op == ep.POWC:
            x, e = S[k, 0], numbers[arg]
            _chain(S, k, x ** e, e * x ** (e - 1.0) if e != 0.0 else 0.0)
        elif op >= ep.NEG and op <= ep.ABS:
            _unary(op, S, k)
        elif op == ep.COMPARE:
            k -= 1
            S[k, 0] = 1.0 if _compare(arg, S[k, 0], S[k + 1, 0]) else 0.0
            S[k, 1], S[k, 2] = 0.0, 0.0
        elif op == ep.WHERE:
            k -= 2
            j = k + 1 if S[k, 0] != 0 else k + 2
            S[k, 0], S[k, 1], S[k, 2] = S[j, 0], S[j, 1], S[j, 2]
        else:
            k -= 1
            _binary(op, S, k)
    out[0], out[1], out[2] = S[0, 0], S[0, 1], S[0, 2]


def programs(expressions) -> tuple:
    """(code, numbers, starts, depth) of expressions in one array each: expression i is
    code[starts[i]:starts[i + 1]], its constants' indices into the shared numbers; depth the
    largest stack any needs."""
    code, numbers, starts, depth = [], [], [0], 1
    for e in expressions:
        c, n = ep.program(e)
        depth = max(depth, ep.depth(c))
        constants = np.isin(c[::2], (ep.CONST, ep.POWC))
        c[1::2][constants] += len(numbers)
        code.extend(c.tolist())
        numbers.extend(n.tolist())
        starts.append(len(code))
    return (np.array(code, dtype=np.int64), np.array(numbers + [0.0]),
            np.array(starts, dtype=np.int64), depth)
