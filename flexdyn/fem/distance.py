"""Distances of points from meshed curves and surfaces (a drawn panel's length scale: its
body points against the clamp's segments or triangles, :mod:`flexdyn.fem.drawn`)."""

from __future__ import annotations

import numpy as np


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(np,) distance of points p (np, d) from the nearest of the segments a-b (ns, d)."""
    ab = b - a
    out = np.full(len(p), np.inf)
    for i in range(0, len(p), 2048):
        q = p[i:i + 2048, None, :]
        s = np.clip(((q - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-300), 0, 1)
        out[i:i + 2048] = np.linalg.norm(q - a - s[..., None] * ab, axis=-1).min(axis=1)
    return out


def triangle_distance(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(np,) distance of points p (np, 3) from the nearest of the triangles tri (nt, 3, 3):
    the least of the distance to the plane inside the triangle and to its three edges."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b - a, c - a)
    n = n / np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
    edges = np.minimum.reduce([_segment_distances(p, u, v)
                               for u, v in ((a, b), (b, c), (c, a))])
    out = np.empty(len(p))
    for i in range(0, len(p), 1024):
        q = p[i:i + 1024, None, :]
        h = ((q - a) * n).sum(-1)                     # signed height above the plane
        f = q - h[..., None] * n                      # foot of the perpendicular
        inside = np.ones(h.shape, dtype=bool)
        for u, v in ((a, b), (b, c), (c, a)):
            inside &= (np.cross(v - u, f - u) * n).sum(-1) >= -1e-12 * (
                np.linalg.norm(v - u, axis=-1) ** 2)
        plane = np.where(inside, np.abs(h), np.inf)
        out[i:i + 1024] = np.minimum(plane, edges[i:i + 1024]).min(axis=1)
    return out


def _segment_distances(p, a, b) -> np.ndarray:
    """(np, ns) distances of points p from each segment a-b."""
    ab = b - a
    q = p[:, None, :]
    s = np.clip(((q - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-300), 0, 1)
    return np.linalg.norm(q - a - s[..., None] * ab, axis=-1)
