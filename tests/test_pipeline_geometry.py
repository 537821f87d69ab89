"""The offset's geometry on build123d parts with known dimensions (issue 2's acceptance list).

U-shape (walls 1–6 mm), rib section (2 mm ribs 6–8 mm apart), a plate stepping
from 1.5 to 5 mm, and a block with a bore and a 90° concave corner, at
resolutions 128 and 256.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import trimesh

from tests import fixtures
from tests.conftest import assert_sound_offset, cached_offset
from varoffset_core.bvh import build_bvh, closest_points
from varoffset_core.grid import VoxelGrid
from varoffset_core.mesh_checks import inside_fraction
from varoffset_core.mesh_input import prepare_part
from varoffset_core.radius_map import parse_radius_map
from varoffset_core.shape_diameter import shape_diameter
from varoffset_core.surface_samples import sample_surface_on_grid_lines

RESOLUTIONS = (128, 256)
PAPER = parse_radius_map("paper")


def feature_segments(mesh: trimesh.Trimesh, angle: float = 0.3) -> np.ndarray:
    """Edges where the faces meet at more than ``angle`` radians, (k, 2, 3) mm."""
    sharp = mesh.face_adjacency_angles > angle
    return mesh.vertices[mesh.face_adjacency_edges[sharp]]


def distance_to_segments(points, segments, chunk=2000) -> np.ndarray:
    """Distance from each point to the nearest segment, (n,) mm."""
    points = np.asarray(points, dtype=np.float64)
    a = segments[:, 0][None]
    ab = (segments[:, 1] - segments[:, 0])[None]
    out = np.empty(len(points))
    for lo in range(0, len(points), chunk):
        p = points[lo:lo + chunk, None, :]
        t = np.clip(np.einsum("ijk,ijk->ij", p - a, np.broadcast_to(ab, (p.shape[0],) + ab.shape[1:]))
                    / np.maximum(np.einsum("ijk,ijk->ij", ab, ab), 1e-300), 0, 1)
        out[lo:lo + chunk] = np.linalg.norm(p - (a + t[..., None] * ab), axis=2).min(axis=1)
    return out


def thickness_samples(mesh, resolution):
    """Samples and their thickness on the pipeline's own grid (without running the other stages)."""
    part = prepare_part(mesh)
    grid = VoxelGrid.around_bounds(part.bounds, PAPER.largest, resolution=resolution)
    samples = sample_surface_on_grid_lines(part.triangles, part.face_normals, grid)
    return samples, shape_diameter(part, samples, grid.voxel_size).thickness, grid.voxel_size


@pytest.mark.parametrize("resolution", RESOLUTIONS)
@pytest.mark.parametrize("wall", [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
def test_u_shape_thickness_is_the_wall(wall, resolution):
    mesh, _ = fixtures.u_shape(wall)
    samples, thickness, h = thickness_samples(mesh, resolution)
    away = distance_to_segments(samples.points, feature_segments(mesh)) >= 2 * wall
    assert away.sum() > 100
    assert abs(np.median(thickness[away]) - wall) <= h / 2 + 0.2


@pytest.mark.parametrize("resolution", RESOLUTIONS)
def test_rib_and_step_thickness(resolution):
    rib_mesh, rib = fixtures.rib_section()
    samples, thickness, h = thickness_samples(rib_mesh, resolution)
    away = distance_to_segments(samples.points, feature_segments(rib_mesh)) >= 2 * rib["rib"]
    assert abs(np.median(thickness[away]) - rib["rib"]) <= h / 2 + 0.2

    step_mesh, step = fixtures.stepped_plate()
    samples, thickness, h = thickness_samples(step_mesh, resolution)
    for side, wall in ((samples.points[:, 0] < 0, step["thin"]), (samples.points[:, 0] > 0, step["thick"])):
        away = side & (distance_to_segments(samples.points, feature_segments(step_mesh)) >= 2 * wall)
        assert away.sum() > 50
        assert abs(np.median(thickness[away]) - wall) <= h / 2 + 0.2


def distance_to_own_face_edges(mesh: trimesh.Trimesh, points, faces) -> np.ndarray:
    """Distance from points on the mesh to the sharp edges bounding the planar face they lie on, (n,) mm.

    ``faces`` gives the triangle each point lies on; triangles in one plane form one face.
    """
    normals = np.round(mesh.face_normals, 6)
    offsets = np.round(np.einsum("ij,ij->i", mesh.face_normals, mesh.triangles[:, 0]), 4)
    _, plane = np.unique(np.column_stack([normals, offsets]), axis=0, return_inverse=True)
    plane = plane.ravel()
    sharp = mesh.face_adjacency_angles > 0.3
    edge_faces = mesh.face_adjacency[sharp]
    segments = mesh.vertices[mesh.face_adjacency_edges[sharp]]
    out = np.full(len(points), np.inf)
    point_plane = plane[faces]
    for pid in np.unique(point_plane):
        own = (plane[edge_faces[:, 0]] == pid) | (plane[edge_faces[:, 1]] == pid)
        sel = point_plane == pid
        if own.any():
            out[sel] = distance_to_segments(points[sel], segments[own])
    return out


def _offset_distance_error(name, resolution, true_thickness, step_x=None):
    mesh, info, result = cached_offset(name, resolution)
    h = result.grid.voxel_size
    r_max = PAPER.largest
    bvh = build_bvh(mesh.triangles)
    # decimation leaves few vertices on flat stretches, so the surface is measured at seeded samples too
    on_offset, _ = trimesh.sample.sample_surface(result.mesh, 20000, seed=0)
    probes = np.vstack([result.mesh.vertices, on_offset])
    dist, face, closest = closest_points(bvh, probes)
    far_from_features = distance_to_own_face_edges(mesh, closest, face) >= r_max
    if step_x is not None:
        far_from_features &= np.abs(closest[:, 0] - step_x) >= r_max
    slit = result.grid.index_to_world(np.argwhere(result.fields["medial_axis"]))
    if len(slit):
        from scipy.spatial import cKDTree

        far_from_slit = cKDTree(slit).query(probes)[0] >= r_max
    else:
        far_from_slit = np.ones(len(dist), bool)
    sel = far_from_features & far_from_slit
    assert sel.sum() > 500, f"too few probes away from edges and slits ({sel.sum()})"
    expected = PAPER(true_thickness(closest[sel]))
    return float(np.median(np.abs(dist[sel] - expected))), h


@pytest.mark.parametrize("resolution", RESOLUTIONS)
@pytest.mark.parametrize("name,true_thickness,step_x", [
    ("u_shape:2", lambda p: np.full(len(p), 2.0), None),
    ("rib_section", lambda p: np.full(len(p), 2.0), None),
    ("stepped_plate", lambda p: np.where(p[:, 0] < 0, 1.5, 5.0), 0.0),
])
def test_offset_distance_follows_the_radius_map(name, true_thickness, step_x, resolution):
    error, h = _offset_distance_error(name, resolution, true_thickness, step_x)
    assert error < max(1.0, 1.5 * h), (error, h)


def _rib_probes(info, result):
    """Points on the medial planes between ribs (where they are medial: above the corner bisectors'
    meeting point, half a gap over the plate, and beyond the clamp), and points beside a rib."""
    h = result.grid.voxel_size
    clamp = result.report["medial"]["min_distance"]
    ys = np.linspace(-0.25 * info["length"], 0.25 * info["length"], 5)
    plane = []
    for x, gap in zip(info["gap_centres"], info["gaps"]):
        low = info["plate"] + max(0.5 * gap, clamp) + 2 * h
        plane += [[x, y, z] for y in ys for z in np.linspace(low, info["plate"] + info["height"] - 1.0, 8)]
    plane = np.array(plane)
    near_rib = np.array([[info["ribs"][0][1] + 1.0, y, info["plate"] + 0.5 * info["height"]] for y in ys])
    return plane, near_rib


def _contains(result, points):
    return inside_fraction(result.mesh.vertices, result.mesh.faces, points)[1]


@pytest.mark.parametrize("resolution", RESOLUTIONS)
def test_rib_section_is_cut_between_the_ribs(resolution):
    mesh, info, result = cached_offset("rib_section", resolution)
    plane, near_rib = _rib_probes(info, result)
    assert not _contains(result, plane).any(), "points on the medial plane between ribs must be outside"
    assert _contains(result, near_rib).all(), "points within the radius of a rib must be inside"
    shells = assert_sound_offset(result, mesh.vertices)
    assert shells.shells == 1
    assert result.report["output"]["severed_pieces"] == 0
    assert int(shells.genus[0]) <= 2


@pytest.mark.parametrize("resolution", RESOLUTIONS)
def test_rib_section_without_medial_axis_fills_the_gap(resolution):
    mesh, info, result = cached_offset("rib_section", resolution, medial_axis=False)
    plane, _ = _rib_probes(info, result)
    assert _contains(result, plane).all()
    assert_sound_offset(result, mesh.vertices)


def test_without_stair_connect_the_rib_cut_fails():
    """Negative control: the same checks fail when stair-connect is off."""
    mesh, info, result = cached_offset("rib_section", 128, stair_connect=False)
    plane, near_rib = _rib_probes(info, result)
    from varoffset_core.mesh_checks import shell_report

    shells = shell_report(result.mesh.vertices, result.mesh.faces)
    passes = (not _contains(result, plane).any() and _contains(result, near_rib).all() and shells.shells == 1
              and result.report["output"]["severed_pieces"] == 0 and int(shells.genus.max()) <= 2)
    assert not passes, "without stair-connect the rib section's cut should leak (tunnels or specks)"


@pytest.mark.parametrize("resolution", RESOLUTIONS)
def test_bore_gets_at_most_a_line_and_corner_its_bisector(resolution):
    mesh, info, result = cached_offset("box_with_bore_and_corner", resolution)
    h = result.grid.voxel_size
    slit = result.grid.index_to_world(np.argwhere(result.fields["medial_axis"]))
    bx, by = info["bore_axis"]
    radial = np.hypot(slit[:, 0] - bx, slit[:, 1] - by)
    in_bore = (radial < info["bore_radius"]) & (slit[:, 2] > 1) & (slit[:, 2] < info["size"] - 1)
    assert radial[in_bore].max(initial=0) <= 3.0 * h, "the cut inside the bore must stay a rod of at most 3 voxels on its axis"
    zs = np.linspace(5, info["size"] - 5, 7)
    core = np.array([[bx + 0.5 * info["bore_radius"], by, z] for z in zs])
    assert _contains(result, core).all(), "the bore must be filled, not carved out"

    cx, cz = info["corner"]
    clamp = result.report["medial"]["min_distance"]
    smallest = float(result.report["radius"]["min"])
    a = np.linspace(clamp + 2 * h, smallest - 2 * h, 5)
    ys = np.linspace(-10, 10, 5)
    bisector = np.array([[cx + t, y, cz + t] for t in a for y in ys])
    assert not _contains(result, bisector).any(), "the 90° corner must be cut along its bisector beyond the clamp"
    beside = np.array([[cx + t, y, cz + t + 1.0] for t in a[:2] for y in ys])
    assert _contains(result, beside).all()
    assert_sound_offset(result, mesh.vertices)


@pytest.mark.parametrize("resolution", RESOLUTIONS)
@pytest.mark.parametrize("name", ["u_shape:2", "stepped_plate", "rotated_rib"])
def test_outputs_are_sound(name, resolution):
    if name == "rotated_rib":
        from varoffset_core import OffsetParams, compute_offset

        mesh = fixtures.rotated(fixtures.rib_section()[0], 30.0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = compute_offset(mesh, OffsetParams(resolution=resolution))
    else:
        mesh, _, result = cached_offset(name, resolution)
    shells = assert_sound_offset(result, mesh.vertices)
    assert shells.shells == 1
