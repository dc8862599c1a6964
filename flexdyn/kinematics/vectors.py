"""3-vectors over the last axis of arrays: the cross product every kinematic rule uses and
its matrix (a leaf, so that the rules built on it need not import the motion of frames)."""

from __future__ import annotations

import numpy as np


def cross(a, b) -> np.ndarray:
    """a x b over the last axis (broadcast): a_(i+1) b_(i+2) - a_(i+2) b_(i+1) by index
    arrays, without np.cross's general-axis overhead, which dominates the motion of one time
    (the coupled models' Newton steps)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.take(_NEXT, -1) * b.take(_AFTER, -1) - a.take(_AFTER, -1) * b.take(_NEXT, -1)


_NEXT, _AFTER = np.array([1, 2, 0]), np.array([2, 0, 1])   # i + 1, i + 2 (mod 3)


def cross_matrix(w) -> np.ndarray:
    """[w]x (3, 3) with [w]x v = w x v."""
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]], dtype=float)
