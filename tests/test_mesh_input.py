"""Reading and preparing the part: vertex merging and the unit warnings."""

import numpy as np
import pytest
import trimesh

from varoffset_core.mesh_input import FILE_UNITS_PREFIX, PartScaleWarning, merge_coincident_vertices, prepare_part


def test_vertex_merge_matches_trimesh_on_a_triangle_soup():
    """An STL-like soup (every corner its own vertex, some jittered below the merge digits, some
    unreferenced vertices) merges exactly as ``Trimesh(process=True)`` does."""
    sphere = trimesh.creation.icosphere(3)
    rng = np.random.default_rng(3)
    soup = sphere.vertices[sphere.faces].reshape(-1, 3) * 37.0
    soup += rng.choice([0.0, 1e-10, -1e-10], size=soup.shape)
    order = rng.permutation(len(soup))
    vertices = np.concatenate([soup[order], rng.normal(size=(50, 3))])
    faces = np.argsort(order).reshape(-1, 3)
    reference = trimesh.Trimesh(vertices, faces, process=True, validate=False)
    merged_v, merged_f = merge_coincident_vertices(vertices, faces)
    assert len(sphere.vertices) <= len(merged_v) < len(soup) // 4
    assert np.array_equal(merged_v, reference.vertices) and np.array_equal(merged_f, reference.faces)


def test_scale_on_top_of_the_files_units_is_warned_about():
    box = trimesh.creation.box((10, 10, 10))
    with pytest.warns(PartScaleWarning, match="multiplies them again"):
        part = prepare_part(box, scale=25.4, units=FILE_UNITS_PREFIX + "STEP)")
    assert np.isclose(np.ptp(part.vertices[:, 0]), 254.0)
    prepare_part(box, scale=25.4)
    prepare_part(box, scale=1.0, units=FILE_UNITS_PREFIX + "STEP)")
