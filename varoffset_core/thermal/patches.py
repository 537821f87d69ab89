"""Design patches: the offset's outer surface tiled into pieces of one temperature each, in millimetres.

The patches are made on the offset *mesh* (its cut by the section plane in 2D), not on the thermal
grid, so every grid sees the same patches: the surface is sampled densely (``SAMPLES_PER_PATCH``
points per patch length), the samples are clustered by k-means on their position and their normal
(weighted ``normal_mm``, so the two walls of a slit, close but opposite, fall into different
patches) into ``round(measure / size)`` patches on a section (measure: the boundary's length,
mm) or ``round(measure / size²)`` in 3D (area, mm²) — clusters smaller than a quarter of a patch
(slivers on chamfers) join their neighbour — and each design face of a grid takes the patch of the
nearest sample on its own side of the surface (``PatchLayout.assign``).
"""

from __future__ import annotations

from dataclasses import dataclass
import warnings

import numpy as np

SAMPLES_PER_PATCH = 8
"""Sample spacing of the offset surface: the patch size over this (in 3D: the edge of the sampling triangles)."""
NEAREST = 16
"""Samples a design face looks among for the nearest on its own side."""
SMALLEST_SHARE = 0.25
"""A cluster smaller than this share of a patch (of its length in 2D, of its area in 3D) joins its neighbour."""


@dataclass
class PatchLayout:
    """Patches on the offset surface, independent of any thermal grid.

    Attributes
    ----------
    points, normals : (s, 3) float
        Samples of the offset surface (mm, outward unit normals).
    weights : (s,) float
        Their length (mm) or area (mm²).
    labels : (s,) int
        Patch of each sample, 0..P-1.
    P : int
    size : float, mm
        The requested patch size.
    measure : float
        Length (mm, 2D) or area (mm²) of the offset surface.
    normal_mm : float
    """

    points: np.ndarray
    normals: np.ndarray
    weights: np.ndarray
    labels: np.ndarray
    P: int
    size: float
    measure: float
    normal_mm: float

    def features(self, points, normals) -> np.ndarray:
        return np.hstack([points, self.normal_mm * normals])

    def assign(self, centres: np.ndarray, normals: np.ndarray):
        """The patch of each design face of a grid (its centre and outward normal).

        A face takes the patch of the nearest sample (by position) on its own side of the surface — a
        sample whose normal points the same way as the face's (positive dot product), which keeps the
        two walls of a slit apart; a face with no such sample among its ``NEAREST`` nearest takes the
        nearest in (position, weighted normal). A staircase face of an inclined or curved surface thus
        goes to the patch beside it whatever its axis-aligned normal.

        Returns
        -------
        labels : (b,) int
            0..P'-1, patches no face reached dropped (a patch narrower than a cell on a coarse grid).
        used : (P',) int
            The layout's patch of each of them.
        """
        from scipy.spatial import cKDTree

        k = min(NEAREST, len(self.points))
        _, idx = cKDTree(self.points).query(centres, k=k)
        idx = idx.reshape(len(centres), k)
        same_side = np.einsum("bkj,bj->bk", self.normals[idx], normals) > 0.0
        near = idx[np.arange(len(centres)), np.argmax(same_side, axis=1)]
        lost = ~same_side.any(axis=1)
        if lost.any():
            _, near[lost] = cKDTree(self.features(self.points, self.normals)).query(
                self.features(centres[lost], normals[lost]))
        used, labels = np.unique(self.labels[near], return_inverse=True)
        return labels.astype(np.int64), used.astype(np.int64)

    def patch_measure(self) -> np.ndarray:
        """Length (mm) or area (mm²) of each patch on the offset surface."""
        return np.bincount(self.labels, self.weights, self.P)


def patch_layout(offset_mesh, section, size: float, normal_mm: float = 5.0, seed: int = 0) -> PatchLayout:
    """Tile the offset's outer surface (or its section) into patches of about ``size`` mm.

    Parameters
    ----------
    offset_mesh : trimesh.Trimesh
    section : (axis, value) or None
    size : float, mm
        Patch length on a section, patch edge (``sqrt`` of the area) in 3D.
    normal_mm : float
        Weight of the normals in the clustering, mm.
    seed : int
    """
    from scipy.cluster.vq import kmeans2

    from .surfaces import surface_samples

    s = surface_samples(offset_mesh, section, size / SAMPLES_PER_PATCH, "the offset")
    measure = s.measure
    n = max(1, int(round(measure / (size if section is not None else size * size))))
    n = min(n, len(s))
    feats = np.hstack([s.points, normal_mm * s.normals])
    if n == len(s):
        labels = np.arange(n)
    else:
        rng = np.random.default_rng(seed)
        init = feats[rng.choice(len(s), size=n, replace=False)]
        with warnings.catch_warnings():
            # a cluster left empty is no fault here: the labels are renumbered below, and P counts the used ones
            warnings.filterwarnings("ignore", message="One of the clusters is empty", category=UserWarning)
            _, labels = kmeans2(feats, init, iter=30, minit="matrix")
    labels = _merge_small(labels, feats, s.weights, SMALLEST_SHARE * (size if section is not None else size * size))
    used, labels = np.unique(labels, return_inverse=True)
    return PatchLayout(points=s.points, normals=s.normals, weights=s.weights, labels=labels.astype(np.int64),
                       P=int(used.size), size=float(size), measure=measure, normal_mm=float(normal_mm))


def _merge_small(labels: np.ndarray, feats: np.ndarray, weights: np.ndarray, smallest: float) -> np.ndarray:
    """Join every cluster smaller than ``smallest`` (length or area) to the cluster its samples lie nearest to.

    k-means on position and weighted normal makes a cluster of every short chamfer or rounded edge whose normal
    differs from its neighbours' (a 0.2 mm chamfer of the slit's end at 45°); such slivers are merged, the
    smallest first, into the neighbour most of their samples are nearest to in the same feature space.
    """
    from scipy.spatial import cKDTree

    labels = labels.copy()
    while True:
        ids, inverse = np.unique(labels, return_inverse=True)
        measure = np.bincount(inverse, weights, ids.size)
        small = np.nonzero(measure < smallest)[0]
        if small.size == 0 or ids.size == 1:
            return labels
        p = ids[small[np.argmin(measure[small])]]
        mine = labels == p
        _, near = cKDTree(feats[~mine]).query(feats[mine])
        labels[mine] = np.bincount(labels[~mine][near]).argmax()
