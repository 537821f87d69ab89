"""Laplacian readings on analytic distance fields, ridge detection and stair-connect."""

import numpy as np
from scipy import ndimage

from varoffset_core.medial_axis import outer_medial_axis, outside_laplacian, ridge_voxels, stair_connect

H = 0.5


def _grid(n=41):
    ax = (np.arange(n) - n // 2) * H
    return np.meshgrid(ax, ax, ax, indexing="ij")


def test_ridge_between_parallel_walls_reads_minus_two():
    x, _, _ = _grid()
    d = 5.0 - np.abs(x)
    lap = outside_laplacian(d, H)
    assert np.isclose(lap[20, 20, 20], -2.0) and np.isclose(lap[25, 20, 20], 0.0)


def test_bisector_of_a_concave_corner_reads_minus_two():
    x, y, _ = _grid()
    d = np.minimum(x, y) + 12.0
    lap = outside_laplacian(d, H)
    assert np.isclose(lap[25, 25, 20], -2.0) and np.isclose(lap[26, 25, 20], 0.0)


def test_bore_reads_only_minus_h_over_radius():
    x, y, _ = _grid()
    r = np.hypot(x, y)
    d = 8.0 - r
    lap = outside_laplacian(d, H)
    interior = np.zeros_like(r, bool)
    interior[1:-1, 1:-1, 1:-1] = True
    ring = (np.abs(r - 4.0) < 0.3) & interior
    assert np.allclose(lap[ring], -H / r[ring], atol=0.03)
    mask = ridge_voxels(lap, -0.5) & (d > 0)
    assert np.all(r[mask] <= 3 * H)


def test_stair_connect_makes_a_diagonal_layer_face_connected():
    mask = np.zeros((20, 20, 6), bool)
    for i in range(18):
        mask[i, i, :] = True
    assert ndimage.label(mask)[1] == 18
    stair_connect(mask, np.full(mask.shape, 5.0, np.float32), 1.0)
    assert ndimage.label(mask)[1] == 1


def test_stair_connect_respects_the_clamp_by_cutting_the_step():
    mask = np.zeros((4, 4, 1), bool)
    mask[0, 0, 0] = mask[1, 1, 0] = True
    sdf = np.full(mask.shape, 0.1, np.float32)
    sdf[1, 1, 0] = 3.0
    stair_connect(mask, sdf, 2.0)
    assert mask.sum() == 1 and mask[1, 1, 0]


def test_clamp_keeps_the_cut_away_from_the_part():
    x, y, _ = _grid()
    d = np.minimum(x, y) + 12.0
    mask = outer_medial_axis(d.astype(np.float32), H, -0.5, 2.0)
    assert mask.any() and d[mask].min() >= 2.0 - H


def test_outer_medial_axis_equals_its_stages_composed():
    """The fused, cropped kernels give exactly the documented composition of the public stages."""
    x, y, z = _grid(45)

    def box(lo, hi):
        q = np.maximum(np.stack([lo[i] - c for i, c in enumerate((x, y, z))]),
                       np.stack([c - hi[i] for i, c in enumerate((x, y, z))]))
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=0)
        return outside + np.minimum(q.max(axis=0), 0.0)

    big = 99.0
    d = np.minimum.reduce([box((-big, -big, -big), (-7.0, big, big)), box((-big, -big, -big), (big, -7.0, 6.0)),
                           box((2.0, -big, -big), (3.5, 5.0, big)), box((-3.0, -3.0, -3.0), (-1.0, 4.0, 3.0))])
    d = d.astype(np.float32)
    cross = ndimage.generate_binary_structure(3, 1)
    for threshold, closing, clamp in ((-0.5, 3, 2.0), (-0.3, 2, 1.2), (-0.8, 0, 1.0)):
        expected = ridge_voxels(outside_laplacian(d, H), threshold) & (d > 0)
        if closing:
            expected = ndimage.binary_dilation(expected, cross, iterations=closing)
            expected = ndimage.binary_erosion(expected, cross, iterations=closing, border_value=1)
        expected &= d >= clamp
        stair_connect(expected, d, clamp - H)
        got = outer_medial_axis(d, H, threshold, clamp, closing_iterations=closing)
        assert expected.sum() > 50
        assert np.array_equal(got, expected)


def test_close_cross_matches_scipy_closing_with_a_set_border():
    from varoffset_core.medial_axis import close_cross

    rng = np.random.default_rng(3)
    cross = ndimage.generate_binary_structure(3, 1)
    mask = rng.random((23, 17, 19)) < 0.1
    mask[0, :, :] = True
    for iterations in (1, 3):
        expected = ndimage.binary_erosion(ndimage.binary_dilation(mask, cross, iterations=iterations), cross,
                                          iterations=iterations, border_value=1)
        assert np.array_equal(close_cross(mask, iterations), expected)


def test_stair_connect_skipping_empty_blocks_changes_nothing():
    """The blocks along z with no voxel set are skipped by their counts: the same result as scanning every
    voxel (counts that never reach zero), on random sparse masks with steps of both kinds and a length along
    z that is not a whole number of blocks, and the counts kept exact."""
    from varoffset_core.medial_axis import STAIR_BLOCK, _stair_connect, stair_block_counts

    rng = np.random.default_rng(11)
    for density in (0.002, 0.02, 0.1):
        mask = rng.random((30, 24, 2 * STAIR_BLOCK + 7)) < density
        sdf = rng.uniform(-1.0, 3.0, mask.shape).astype(np.float32)
        counted, scanned = mask.copy(), mask.copy()
        block_count = stair_block_counts(counted)
        steps = _stair_connect(counted, sdf, np.float32(1.0), 8, block_count)
        # a count far above a block's size never falls to zero, nor past the uint8's room
        never_empty = np.full(block_count.shape, 4 * STAIR_BLOCK, np.uint8)
        assert steps == _stair_connect(scanned, sdf, np.float32(1.0), 8, never_empty) > 0
        assert np.array_equal(counted, scanned)
        assert np.array_equal(block_count, stair_block_counts(counted))
        per_block = [np.count_nonzero(counted[:, :, k:k + STAIR_BLOCK], axis=2)
                     for k in range(0, mask.shape[2], STAIR_BLOCK)]
        assert np.array_equal(block_count, np.stack(per_block, axis=2))
