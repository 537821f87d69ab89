"""Shared test helpers: the real meshes, cached pipeline runs, and independent geometry oracles."""

from __future__ import annotations

import functools
import os
from pathlib import Path
import warnings

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
MESHES = Path(os.environ.get("VAROFFSET_MESHES", REPO.parent / "shared" / "meshes"))


def real_mesh(name: str) -> Path:
    """Path of a mesh in ``../shared/meshes``; skips the test when the folder or file is absent."""
    path = MESHES / name
    if not path.exists():
        pytest.skip(f"{path} not found: the real meshes live in ../shared/meshes next to the repository "
                    "(set VAROFFSET_MESHES to their folder)")
    return path


@functools.lru_cache(maxsize=None)
def cached_offset(fixture_name: str, resolution: int, **params):
    """``compute_offset`` of a build123d fixture, computed once per session."""
    from tests import fixtures
    from varoffset_core import OffsetParams, compute_offset

    builder, _, arg = fixture_name.partition(":")
    mesh, info = getattr(fixtures, builder)(float(arg)) if arg else getattr(fixtures, builder)()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = compute_offset(mesh, OffsetParams(resolution=resolution, **params))
    return mesh, info, result


def winding_numbers_brute_force(vertices, faces, points, chunk: int = 200_000):
    """Exact generalized winding numbers by summing every triangle's solid angle (van Oosterom–Strackee)."""
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.zeros(len(points))
    per = max(1, chunk // max(len(tri), 1))
    for lo in range(0, len(points), per):
        p = points[lo:lo + per, None, None, :]
        r = tri[None] - p
        la, lb, lc = (np.linalg.norm(r[:, :, k], axis=2) for k in range(3))
        a, b, c = r[:, :, 0], r[:, :, 1], r[:, :, 2]
        det = np.einsum("ijk,ijk->ij", a, np.cross(b, c))
        den = la * lb * lc + np.einsum("ijk,ijk->ij", a, b) * lc + np.einsum("ijk,ijk->ij", a, c) * lb \
            + np.einsum("ijk,ijk->ij", b, c) * la
        out[lo:lo + per] = (2.0 * np.arctan2(det, den)).sum(axis=1) / (4.0 * np.pi)
    return out


def pymeshlab_self_intersections(vertices, faces) -> int:
    """Faces MeshLab selects as self-intersecting (an oracle independent of ours)."""
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int32)))
    ms.compute_selection_by_self_intersections_per_face()
    return int(ms.current_mesh().selected_face_number())


def assert_sound_offset(result, part_vertices, all_inside: bool = True):
    """One closed, outward shell per part cluster, no self-intersections (MeshLab's check), part inside."""
    from varoffset_core.mesh_checks import inside_fraction, shell_report

    mesh = result.mesh
    shells = shell_report(mesh.vertices, mesh.faces)
    assert shells.closed, (shells.boundary_edges, shells.nonmanifold_edges, shells.misoriented_edges)
    assert np.all(shells.volumes > 0), shells.volumes
    assert pymeshlab_self_intersections(mesh.vertices, mesh.faces) == 0
    fraction, _ = inside_fraction(mesh.vertices, mesh.faces, part_vertices)
    assert fraction >= (1.0 if all_inside else 0.99), fraction
    return shells
