"""First-hit ray casting through Intel Embree (the ``embreex`` binding).

Embree is a hard dependency: the shape diameter function casts tens of
millions of rays, which trimesh's pure-numpy fallback cannot do in useful time.
Coordinates are shifted to the mesh's lower corner before the conversion to
float32 that Embree needs, so large coordinates keep their precision. The
binding releases the GIL, so large batches are split over one thread per core.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
import os

import numpy as np

from .errors import VarOffsetError

MIN_RAYS_PER_THREAD = 50_000


class RayEngineError(VarOffsetError, RuntimeError):
    """The Embree ray engine is missing or unusable."""


class RayCaster:
    """First hits of rays against a fixed triangle mesh.

    Parameters
    ----------
    vertices : (n, 3) float, mm
    faces : (m, 3) int

    Examples
    --------
    >>> import trimesh
    >>> box = trimesh.creation.box((2, 2, 2))
    >>> caster = RayCaster(box.vertices, box.faces)
    >>> t, face = caster.first_hits(np.zeros((1, 3)), np.array([[1.0, 0, 0]]))
    >>> round(float(t[0]), 6)
    1.0
    """

    def __init__(self, vertices, faces):
        try:
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh
        except ImportError as exc:
            raise RayEngineError(
                "the Embree ray engine (embreex) cannot be imported, and the slow fallback is not used — "
                "install it: pip install embreex") from exc
        vertices = np.asarray(vertices, dtype=np.float64)
        self._shift = vertices.min(axis=0)
        self._scene = rtcore_scene.EmbreeScene()
        TriangleMesh(scene=self._scene, vertices=(vertices - self._shift).astype(np.float32),
                     indices=np.asarray(faces, dtype=np.int32))

    def first_hits(self, origins, directions):
        """Distance and triangle of the first hit of each ray.

        Parameters
        ----------
        origins : (k, 3) float, mm
        directions : (k, 3) float
            Unit vectors.

        Returns
        -------
        distance : (k,) float64, mm
            ``inf`` where nothing is hit.
        face : (k,) int64
            -1 where nothing is hit.
        """
        origins = (np.asarray(origins, dtype=np.float64) - self._shift).astype(np.float32)
        directions = np.asarray(directions, dtype=np.float32)
        k = origins.shape[0]
        threads = min(os.cpu_count() or 1, max(1, k // MIN_RAYS_PER_THREAD))
        if threads <= 1:
            return self._run(origins, directions)
        edges = np.linspace(0, k, threads + 1).astype(np.int64)
        with ThreadPoolExecutor(threads) as pool:
            parts = list(pool.map(lambda ab: self._run(origins[ab[0]:ab[1]], directions[ab[0]:ab[1]]),
                                  zip(edges[:-1], edges[1:])))
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    def _run(self, origins, directions):
        out = self._scene.run(origins, directions, output=1)
        face = np.asarray(out["primID"], dtype=np.int64)
        dist = np.asarray(out["tfar"], dtype=np.float64)
        missed = face < 0
        dist[missed] = np.inf
        face[missed] = -1
        return dist, face
