"""Distances of points from meshed curves and surfaces (a drawn panel's length scale: its
body points against the clamp's segments or triangles, :mod:`flexdyn.input.drawing`). Points go
in chunks, so that the (points, elements) temporaries stay small."""

from __future__ import annotations

import numpy as np

CHUNK = 1024     # points per chunk


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(np,) distance of points p (np, d) from the nearest of the segments a-b (ns, d)."""
    out = np.empty(len(p))
    for i in range(0, len(p), CHUNK):
        out[i:i + CHUNK] = _segment_distances(p[i:i + CHUNK], a, b).min(axis=1)
    return out


def triangle_distance(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(np,) distance of points p (np, 3) from the nearest of the triangles tri (nt, 3, 3):
    the least of the distance to the plane inside the triangle and to its three edges."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b - a, c - a)
    n = n / np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
    sides = ((a, b), (b, c), (c, a))
    out = np.empty(len(p))
    for i in range(0, len(p), CHUNK):
        pc = p[i:i + CHUNK]
        q = pc[:, None, :]
        h = ((q - a) * n).sum(-1)                     # signed height above the plane
        f = q - h[..., None] * n                      # foot of the perpendicular
        inside = np.ones(h.shape, dtype=bool)
        for u, v in sides:
            inside &= (np.cross(v - u, f - u) * n).sum(-1) >= -1e-12 * (
                np.linalg.norm(v - u, axis=-1) ** 2)
        plane = np.where(inside, np.abs(h), np.inf)
        edges = np.minimum.reduce([_segment_distances(pc, u, v) for u, v in sides])
        out[i:i + CHUNK] = np.minimum(plane, edges).min(axis=1)
    return out


def _segment_distances(p, a, b) -> np.ndarray:
    """(np, ns) distances of points p from each segment a-b."""
    ab = b - a
    q = p[:, None, :]
    s = np.clip(((q - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-300), 0, 1)
    return np.linalg.norm(q - a - s[..., None] * ab, axis=-1)
