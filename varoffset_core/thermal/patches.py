"""Design patches: the outer boundary faces clustered into groups of one temperature each."""

from __future__ import annotations

import numpy as np


def make_patches(centres: np.ndarray, normals: np.ndarray, n_patches: int, normal_mm: float = 5.0,
                 seed: int = 0):
    """Cluster boundary faces by k-means on their centre and (weighted) normal.

    Parameters
    ----------
    centres : (b, 3) float, mm
    normals : (b, 3) float
        Outward unit normals; weighted by ``normal_mm`` so that the two walls of
        a slit (close but opposite) fall into different patches.
    n_patches : int
    seed : int

    Returns
    -------
    labels : (b,) int
        Patch of each face, 0..P-1 (empty clusters dropped).
    P : int
        Number of patches.
    """
    from scipy.cluster.vq import kmeans2

    b = centres.shape[0]
    if n_patches >= b:
        return np.arange(b), b
    feats = np.hstack([centres, normal_mm * normals])
    rng = np.random.default_rng(seed)
    init = feats[rng.choice(b, size=n_patches, replace=False)]
    _, labels = kmeans2(feats, init, iter=30, minit="matrix")
    used, labels = np.unique(labels, return_inverse=True)
    return labels.astype(np.int64), int(used.size)
