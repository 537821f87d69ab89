"""Geometry checks for the in-FreeCAD tests, on plain arrays (numpy only)."""

from __future__ import annotations

import numpy as np

CHUNK_POINTS = 64


def winding_numbers(vertices, faces, points) -> np.ndarray:
    """Generalised winding number of a closed triangle mesh at points (1 inside, 0 outside).

    Parameters
    ----------
    vertices : (n, 3) float, mm
    faces : (m, 3) int
    points : (p, 3) float, mm

    Returns
    -------
    (p,) float64
    """
    triangles = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]
    points = np.asarray(points, dtype=np.float64)
    out = np.empty(len(points))
    for start in range(0, len(points), CHUNK_POINTS):
        p = points[start:start + CHUNK_POINTS]
        a, b, c = (triangles[None, :, i, :] - p[:, None, :] for i in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        det = np.einsum("ijk,ijk->ij", a, np.cross(b, c))
        div = (la * lb * lc + np.einsum("ijk,ijk->ij", a, b) * lc + np.einsum("ijk,ijk->ij", b, c) * la
               + np.einsum("ijk,ijk->ij", c, a) * lb)
        out[start:start + CHUNK_POINTS] = np.arctan2(det, div).sum(axis=1) / (2 * np.pi)
    return out


def distances_to_points(points, targets) -> np.ndarray:
    """Distance from each of ``points`` (p, 3) to the nearest of ``targets`` (t, 3), mm."""
    points = np.asarray(points, dtype=np.float64)
    targets = np.asarray(targets, dtype=np.float64)
    out = np.empty(len(points))
    for start in range(0, len(points), CHUNK_POINTS):
        d = np.linalg.norm(points[start:start + CHUNK_POINTS, None, :] - targets[None, :, :], axis=2)
        out[start:start + CHUNK_POINTS] = d.min(axis=1)
    return out
