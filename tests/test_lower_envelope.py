"""Separable lower envelopes: exact EDT labels and exact power transforms with off-node centres."""

import numpy as np
from scipy import ndimage

from tests.dense_envelope import parabolas_on_lines
from varoffset_core.lower_envelope import nearest_seed, transform_axis


def test_nearest_seed_matches_scipy_edt():
    rng = np.random.default_rng(0)
    seeds = rng.random((30, 20, 25)) < 0.01
    label = nearest_seed(seeds)
    ijk = np.stack(np.unravel_index(label, seeds.shape))
    ours = np.sqrt(((ijk - np.indices(seeds.shape)) ** 2).sum(axis=0))
    assert np.allclose(ours, ndimage.distance_transform_edt(~seeds))


def test_power_transform_of_spheres_on_lines_is_exact():
    rng = np.random.default_rng(1)
    shape = (24, 18, 20)
    m = 150
    line = np.stack([rng.integers(0, shape[0], m), rng.integers(0, shape[2], m)], axis=1)
    pos = rng.uniform(0, shape[1] - 1, m)
    radius = rng.uniform(1, 4, m)
    values, labels = parabolas_on_lines(shape, 1, line, pos, -radius ** 2, np.arange(m), dtype=np.float64)
    transform_axis(values, labels, 0)
    transform_axis(values, labels, 2)
    centres = np.stack([line[:, 0], pos, line[:, 1]], axis=1)
    nodes = np.stack(np.indices(shape), axis=-1).reshape(-1, 3)
    power = ((nodes[:, None, :] - centres[None]) ** 2).sum(-1) - radius[None] ** 2
    assert np.allclose(values.ravel(), power.min(axis=1))
    assert np.all(labels.ravel() == power.argmin(axis=1))
