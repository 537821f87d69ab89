"""Fast winding numbers against the exact sum of solid angles."""

import numpy as np
import trimesh

from tests.conftest import winding_numbers_brute_force
from varoffset_core.winding_number import build_winding_tree, winding_numbers


def test_matches_exact_sum_near_and_far():
    mesh = trimesh.creation.icosphere(4, radius=5.0)
    rng = np.random.default_rng(0)
    far = rng.uniform(-15, 15, (600, 3))
    far = far[np.abs(np.linalg.norm(far, axis=1) - 5.0) > 1.0][:400]
    surface, _ = trimesh.sample.sample_surface(mesh, 400, seed=1)
    near = surface + rng.normal(scale=0.05, size=surface.shape)
    points = np.concatenate([far, near])
    exact = winding_numbers_brute_force(mesh.vertices, mesh.faces, points)
    fast = winding_numbers(build_winding_tree(mesh.triangles), points)
    assert np.abs(fast[:400] - exact[:400]).max() < 1e-2
    assert np.abs(fast - exact).max() < 0.05
    assert np.all((fast >= 0.5) == (exact >= 0.5))


def test_open_surface_and_inverted_body():
    box = trimesh.creation.box((2, 2, 2))
    inverted = box.triangles[:, ::-1]
    assert np.allclose(winding_numbers(build_winding_tree(inverted), [[0, 0, 0]]), -1.0, atol=1e-9)
    half = box.triangles[box.triangles_center[:, 2] < 0.99]
    w = winding_numbers(build_winding_tree(half), [[0, 0, 0], [0, 0, 10]])
    assert 0.5 < w[0] < 1.0 and abs(w[1]) < 0.05
