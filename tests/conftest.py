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


def _orient3d(a, b, c, d):
    """Sign of det[b - a, c - a, d - a] in exact rational arithmetic."""
    u, v, w = [q - p for q, p in zip(b, a)], [q - p for q, p in zip(c, a)], [q - p for q, p in zip(d, a)]
    det = u[0] * (v[1] * w[2] - v[2] * w[1]) - u[1] * (v[0] * w[2] - v[2] * w[0]) + u[2] * (v[0] * w[1] - v[1] * w[0])
    return (det > 0) - (det < 0)


def _orient2d(a, b, c):
    det = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    return (det > 0) - (det < 0)


def _segments_meet_2d(p, q, a, b):
    d1, d2, d3, d4 = _orient2d(a, b, p), _orient2d(a, b, q), _orient2d(p, q, a), _orient2d(p, q, b)
    if d1 * d2 > 0 or d3 * d4 > 0:
        return False
    if d1 == d2 == d3 == d4 == 0:  # collinear: do the spans overlap?
        return all(min(p[k], q[k]) <= max(a[k], b[k]) and min(a[k], b[k]) <= max(p[k], q[k]) for k in range(2))
    return True


def _segment_meets_triangle(p, q, tri):
    """Whether the closed segment pq and the closed triangle meet, exactly."""
    a, b, c = tri
    op, oq = _orient3d(a, b, c, p), _orient3d(a, b, c, q)
    if op * oq > 0:
        return False
    if op == oq == 0:
        # coplanar: in the projection that drops the normal's largest axis
        u, v = [y - x for y, x in zip(b, a)], [y - x for y, x in zip(c, a)]
        normal = [abs(u[1] * v[2] - u[2] * v[1]), abs(u[2] * v[0] - u[0] * v[2]), abs(u[0] * v[1] - u[1] * v[0])]
        keep = [k for k in range(3) if k != normal.index(max(normal))]
        p2, q2, t2 = [p[k] for k in keep], [q[k] for k in keep], [[x[k] for k in keep] for x in tri]
        for point in (p2, q2):
            signs = {_orient2d(t2[i], t2[(i + 1) % 3], point) for i in range(3)} - {0}
            if len(signs) <= 1:
                return True
        return any(_segments_meet_2d(p2, q2, t2[i], t2[(i + 1) % 3]) for i in range(3))
    s = {_orient3d(p, q, a, b), _orient3d(p, q, b, c), _orient3d(p, q, c, a)} - {0}
    return len(s) <= 1


def _triangles_meet(t1, t2):
    """Whether two closed triangles (3 points of exact coordinates each) share a point."""
    return any(_segment_meets_triangle(t1[i], t1[(i + 1) % 3], t2) for i in range(3)) or \
        any(_segment_meets_triangle(t2[i], t2[(i + 1) % 3], t1) for i in range(3))


def pymeshlab_self_intersections(vertices, faces) -> int:
    """Faces MeshLab selects as self-intersecting (an oracle independent of ours), each confirmed exactly.

    MeshLab's test (Möller's, in floating point) also selects faces that lie exactly in one plane with a
    face they do not touch, which flat regions of marching cubes' output make; so a selected face counts
    only if it meets another selected face in exact rational arithmetic (``fractions``), or shares a
    vertex with one (MeshLab's verdict kept as it is).
    """
    from fractions import Fraction

    import pymeshlab

    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertices, faces.astype(np.int32)))
    ms.compute_selection_by_self_intersections_per_face()
    selected = np.flatnonzero(ms.current_mesh().face_selection_array())
    exact = {int(f): [[Fraction(float(x)) for x in vertices[v]] for v in faces[f]] for f in selected}
    confirmed = set()
    for i, f in enumerate(selected):
        for g in selected[i + 1:]:
            if set(faces[f].tolist()) & set(faces[g].tolist()) or _triangles_meet(exact[int(f)], exact[int(g)]):
                confirmed |= {int(f), int(g)}
    return len(confirmed)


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
