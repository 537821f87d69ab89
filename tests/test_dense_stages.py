"""The memory-lean stages against the dense ones they replace, on small random inputs.

The cut works in place and keeps the offset only at the slit's neighbourhood: it must give the dense
cut's field and slit bit for bit (``tests/data/dense_stages.npz``, written by the dense core). The sphere
union keeps labels only: the same signs as the dense transform's and distances within float32
rounding. The signed distance's refinement runs in place with two planes of new values: the same
result as a sweep that reads one grid and writes another.
"""

import numpy as np
import pytest

from tests.dense_cases import CUT_H, CUT_SEEDS, cut_case
from tests.dense_envelope import minimum_into, parabolas_on_lines
from varoffset_core.grid import VoxelGrid
from varoffset_core.isosurface import cut_offset_field, face_neighbourhood
from varoffset_core.lower_envelope import transform_axis
from varoffset_core.offset_field import sphere_union_field
from varoffset_core.signed_distance import _refine_plane, refine_sweep
from varoffset_core.surface_samples import SurfaceSamples

DENSE = np.load(__import__("pathlib").Path(__file__).parent / "data" / "dense_stages.npz")


@pytest.mark.parametrize("seed", CUT_SEEDS)
@pytest.mark.parametrize("overwrite", [False, True])
def test_cut_in_place_equals_the_dense_cut(seed, overwrite):
    offset, medial, sdf = cut_case(seed)
    kept = offset.copy()
    cut = cut_offset_field(offset, medial, CUT_H, part_sdf=sdf, min_fill=0.5 * CUT_H, overwrite=overwrite)
    assert np.array_equal(cut.field, DENSE[f"cut{seed}_field"])
    assert np.array_equal(cut.slit, DENSE[f"cut{seed}_slit"])
    assert [cut.filled_voxels, cut.inside_regions] == DENSE[f"cut{seed}_counts"].tolist()
    assert (cut.field is offset) == overwrite
    if not overwrite:
        assert np.array_equal(offset, kept), "the input is left as it was"


def test_face_neighbourhood_is_the_dilation_by_the_cross():
    from scipy import ndimage

    rng = np.random.default_rng(7)
    mask = rng.random((9, 8, 7)) < 0.05
    grown = ndimage.binary_dilation(mask, ndimage.generate_binary_structure(3, 1))
    assert np.array_equal(face_neighbourhood(np.flatnonzero(mask), mask.shape), np.flatnonzero(grown))


def _dense_union(grid, samples, radii):
    """The dense transform: values and labels on full grids, one pair per group of samples."""
    h = grid.voxel_size
    power = -(radii / h) ** 2
    index = np.arange(len(samples))
    position = (samples.points - grid.origin_array) / h

    def first(axis):
        sel = samples.axis == axis
        return parabolas_on_lines(grid.shape, axis, samples.line[sel], position[sel, axis], power[sel], index[sel])

    values, labels = first(0)
    transform_axis(values, labels, 1)
    ov, ol = first(1)
    transform_axis(ov, ol, 0)
    minimum_into(values.reshape(-1), labels.reshape(-1), ov.reshape(-1), ol.reshape(-1))
    ov, ol = first(2)
    transform_axis(ov, ol, 0)
    transform_axis(ov, ol, 1)
    transform_axis(values, labels, 2)
    minimum_into(values.reshape(-1), labels.reshape(-1), ov.reshape(-1), ol.reshape(-1))
    nodes = grid.node_positions(np.arange(grid.num_voxels)).reshape(*grid.shape, 3)
    return np.linalg.norm(nodes - samples.points[labels], axis=3) - radii[labels], values


@pytest.mark.parametrize("seed, shape", [(0, (21, 17, 15)), (1, (21, 17, 15)), (2, (21, 17, 15)),
                                         (3, (15, 13, 41))])
def test_label_only_sphere_union_matches_the_dense_transform(seed, shape):
    # 15 and 41 z planes: the y- and z-line groups go in two and in six slabs (the last one shorter)
    rng = np.random.default_rng(seed)
    grid = VoxelGrid(origin=(-1.0, 0.5, 0.0), voxel_size=0.5, shape=shape)
    n = 80
    axis = rng.integers(0, 3, n).astype(np.int8)
    line = np.stack([rng.integers(2, 14, n), rng.integers(2, 14, n)], axis=1)
    points = np.empty((n, 3))
    for k in range(n):
        others = [a for a in range(3) if a != axis[k]]
        # a line inside the grid (clipping changes nothing on the 21 x 17 x 15 grid)
        line[k] = np.minimum(line[k], np.array(shape)[others] - 2)
        points[k, others] = grid.origin_array[others] + 0.5 * line[k]
        points[k, axis[k]] = grid.origin[axis[k]] + rng.uniform(1, 6.5)
    radii = rng.uniform(0.6, 2.5, n)
    samples = SurfaceSamples(points, np.zeros((n, 3)), np.zeros(n, np.int64), axis, line)
    field = sphere_union_field(grid, samples, radii)
    dense, power = _dense_union(grid, samples, radii)
    assert np.array_equal(field < 0, dense < 0)
    # a node where two spheres' powers tie within float32 rounding may take either: the dense values are
    # float32, so ties are judged by its rounding
    tie = np.abs(field - dense) > 1e-5
    assert tie.mean() < 0.01
    nodes = grid.node_positions(np.arange(grid.num_voxels)).reshape(*grid.shape, 3)
    own = (np.linalg.norm(nodes[..., None, :] - points, axis=-1) ** 2 - radii ** 2)[tie] / 0.25
    lab_power = np.sort(own, axis=1)[:, :2]
    assert np.all(lab_power[:, 1] - lab_power[:, 0] < 1e-3 * np.maximum(1.0, np.abs(lab_power[:, 0])))


def test_in_place_refine_sweep_equals_a_sweep_into_a_second_grid():
    import trimesh

    from varoffset_core.mesh_input import prepare_part

    part = prepare_part(trimesh.creation.icosphere(2, radius=3.3))
    rng = np.random.default_rng(3)
    shape = np.array([13, 11, 12], np.int64)
    origin = np.array([-4.0, -3.5, -3.8])
    h = 0.6
    n = int(np.prod(shape))
    tri = rng.integers(0, len(part.faces), n).astype(np.int32)
    dist = rng.uniform(0.0, 4.0, n).astype(np.float32)
    active = rng.random((13, 11)) < 0.7
    # the Jacobi sweep: every plane from the untouched input, into separate arrays
    want_tri, want_dist = tri.copy(), dist.copy()
    want_changed = np.zeros((13, 11), bool)
    plane = 11 * 12
    for i in range(13):
        out_tri, out_dist = np.empty(plane, np.int32), np.empty(plane, np.float32)
        below = tri[max(i - 1, 0) * plane:max(i, 1) * plane]
        above = tri[min(i + 1, 12) * plane:(min(i + 1, 12) + 1) * plane]
        _refine_plane(dist, part.triangles, origin, h, shape, 2.5, i, below, tri[i * plane:(i + 1) * plane], above,
                      active, want_changed, out_tri, out_dist, True)
        rows = np.repeat(active[i], 12)
        want_tri[i * plane:(i + 1) * plane][rows] = out_tri[rows]
        want_dist[i * plane:(i + 1) * plane][rows] = out_dist[rows]
    changed = np.zeros((13, 11), bool)
    refine_sweep(tri, dist, part.triangles, origin, h, shape, 2.5, active, changed, every_neighbour=True)
    assert np.array_equal(tri, want_tri) and np.array_equal(dist, want_dist)
    assert np.array_equal(changed, want_changed) and changed.any()
    # the ids that changed carry the flag, the others not
    flagged = (want_tri < 0).reshape(13, 11, 12)
    assert np.array_equal(flagged.any(axis=2), changed) and flagged.sum() < n


@pytest.mark.parametrize("seed", range(6))
def test_sweeps_after_the_first_try_only_the_changed_neighbours_and_agree_with_trying_all(seed):
    import trimesh

    from varoffset_core.mesh_input import prepare_part
    from varoffset_core.signed_distance import TRIANGLE_BITS, _distance_to_labels, grow_rows

    # an icosphere's corners are shared by five or six triangles: exact ties, where the sweeps that try
    # every neighbour flip between triangles as the stored distance rounds
    part = prepare_part(trimesh.creation.icosphere(1 + seed % 3, radius=3.3))
    rng = np.random.default_rng(seed)
    shape = np.array([15, 13, 14], np.int64)
    origin = np.array([-4.5, -3.9, -4.2])
    h = 0.6
    n = int(np.prod(shape))
    labels = rng.integers(0, len(part.faces), n).astype(np.int32)
    start = np.empty(n, np.float32)
    _distance_to_labels(labels, part.triangles, origin, h, shape, start)
    results = []
    for incremental in (True, False):
        tri, dist = labels.copy(), start.copy()
        active = np.ones((15, 13), bool)
        changed = np.zeros((15, 13), bool)
        moved = []
        for sweep in range(6):
            refine_sweep(tri, dist, part.triangles, origin, h, shape, 10.0, active, changed,
                         every_neighbour=sweep == 0 or not incremental)
            moved.append(int(changed.sum()))
            active = grow_rows(changed)
        results.append((tri & TRIANGLE_BITS, dist))
    assert np.array_equal(results[0][0], results[1][0])
    assert np.array_equal(results[0][1], results[1][1])
    # the later sweeps did move triangles (random labels are far from converged)
    assert moved[2] > 0


def test_grow_rows_is_the_square_dilation():
    from scipy import ndimage

    from varoffset_core.signed_distance import grow_rows

    rows = np.random.default_rng(5).random((17, 13)) < 0.08
    assert np.array_equal(grow_rows(rows), ndimage.binary_dilation(rows, np.ones((3, 3), bool)))


def test_a_run_without_its_grids_makes_the_same_mesh():
    from tests.fixtures import u_shape
    from varoffset_core.params import OffsetParams
    from varoffset_core.pipeline import compute_offset

    part = u_shape()[0]
    params = OffsetParams(resolution=48)
    kept = compute_offset(part, params)
    lean = compute_offset(part, params, keep_grids=False)
    assert np.array_equal(kept.mesh.vertices, lean.mesh.vertices)
    assert np.array_equal(kept.mesh.faces, lean.mesh.faces)
    assert {"part_sdf", "medial_axis", "offset_field"} <= set(kept.fields)
    assert not {"part_sdf", "medial_axis", "offset_field"} & set(lean.fields)
    assert kept.report["medial"] == lean.report["medial"] and lean.report["medial"]["voxels"] > 0
    assert len(lean.fields["samples"]) == len(kept.fields["samples"]) > 0


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_floods_find_what_the_label_grid_finds(seed):
    from varoffset_core.isosurface import count_regions, trapped_mask
    from varoffset_core.regions import label_regions

    mask = np.random.default_rng(seed).random((30, 25, 20)) < (0.55 + 0.03 * seed)
    labels, count = label_regions(mask)
    assert count_regions(mask) == count > 1
    on_border = np.zeros(count + 1, bool)
    for axis in range(3):
        for end in (0, -1):
            on_border[np.take(labels, end, axis=axis)] = True
    on_border[0] = False
    want = ~on_border[labels] & mask
    got = trapped_mask(mask)
    assert want.any() and np.array_equal(got, want)
