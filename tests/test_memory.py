"""Memory planning (``memory.py``): the estimate's terms, the limit, and runs over a million triangles measured.

The command-line runs are measured from outside (``benchmarks/measure.py``: the process's
``VmHWM``, polled), each in a cold process, so the peak is the run's own.
"""

from __future__ import annotations

import dataclasses
import math
import re
import sys
import types
import warnings

import numpy as np
import pytest
import trimesh

from benchmarks import measure
from varoffset_core import memory
from varoffset_core.errors import MemoryBudgetError
from varoffset_core.grid import VoxelGrid
from varoffset_core.mesh_input import prepare_part
from varoffset_core.params import OffsetParams

PY = sys.executable
GIB = 2 ** 30
MIB = 2 ** 20
BIG_SUBDIVISIONS = 8
"""``icosphere(8)``: 1,310,720 triangles, a 65 MB binary STL."""
SMALL_GRID = 32


@pytest.fixture(scope="module")
def big_input(tmp_path_factory):
    """An icosphere of over a million triangles (radius 20 mm), as a mesh and as a binary STL."""
    mesh = trimesh.creation.icosphere(subdivisions=BIG_SUBDIVISIONS, radius=20.0)
    path = tmp_path_factory.mktemp("big") / "sphere.stl"
    mesh.export(path)
    assert len(mesh.faces) > 1_000_000
    return mesh, path


def run_measured(*args, timeout_s=300.0):
    command = [PY, "-m", "varoffset_core", *map(str, args), "--quiet"]
    return measure.run_limited(command, timeout_s=timeout_s, memory_limit_mb=8192)


def box_part(extents=(40.0, 30.0, 2.0)):
    return prepare_part(trimesh.creation.box(extents))


def estimate_for(part, params: OffsetParams, inner_voxels: int = 0):
    """The estimate ``compute_offset`` checks, for a fresh command-line process."""
    radius_map = params.validate()
    grid = VoxelGrid.around_bounds(part.bounds, radius_map.largest, resolution=params.resolution)
    reading = memory.estimate_input(part, base=memory.BASELINE_BYTES)
    return memory.estimate_run(part, grid, params, radius_map, base=reading.base, inner_voxels=inner_voxels), grid


# --- the counts ------------------------------------------------------------------------------------------------

def test_file_triangles_from_the_size(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=3)
    binary = tmp_path / "b.stl"
    sphere.export(binary)
    assert memory.file_triangles(binary) == len(sphere.faces)
    ascii_stl = tmp_path / "a.stl"
    sphere.export(ascii_stl, file_type="stl_ascii")
    assert 0.8 * len(sphere.faces) <= memory.file_triangles(ascii_stl) <= len(sphere.faces)
    for suffix in (".ply", ".off"):
        sphere.export(tmp_path / f"s{suffix}")
        assert memory.file_triangles(tmp_path / f"s{suffix}") == len(sphere.faces)
    sphere.export(tmp_path / "s.obj")
    assert memory.file_triangles(tmp_path / "s.obj") is None
    (tmp_path / "bad.off").write_bytes(b"not an OFF file")
    assert memory.file_triangles(tmp_path / "bad.off") is None
    truncated = tmp_path / "t.stl"
    truncated.write_bytes(binary.read_bytes()[:-10])
    assert memory.file_triangles(truncated) is None
    assert memory.file_triangles(tmp_path / "missing.stl") is None


def test_predicted_samples_match_the_samples_taken():
    from varoffset_core.surface_samples import sample_surface_on_grid_lines

    mesh = trimesh.creation.box((40.0, 30.0, 6.0))
    mesh.apply_transform(trimesh.transformations.euler_matrix(0.3, 0.5, 0.2))
    part = prepare_part(mesh)
    grid = VoxelGrid.around_bounds(part.bounds, 4.0, resolution=96)
    taken = len(sample_surface_on_grid_lines(part.triangles, part.face_normals, grid))
    assert memory.predicted_samples(part.triangles, grid.voxel_size) == pytest.approx(taken, rel=0.03)


def _steiner_dilated_hull_area(points, r):
    """The exact area of the convex hull of ``points`` grown by r (Steiner: A + r·Σ L θ + 4πr²), through scipy."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(points)
    corners = points[hull.simplices]
    area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1).sum()
    normals = hull.equations[:, :3]
    face = np.repeat(np.arange(len(hull.simplices)), 3)
    opposite = np.tile(np.arange(3), len(hull.simplices))
    other = hull.neighbors.ravel()
    once = face < other
    face, opposite, other = face[once], opposite[once], other[once]
    ends = hull.simplices[face, (opposite + 1) % 3], hull.simplices[face, (opposite + 2) % 3]
    length = np.linalg.norm(points[ends[0]] - points[ends[1]], axis=1)
    angle = np.arccos(np.clip(np.einsum("ij,ij->i", normals[face], normals[other]), -1.0, 1.0))
    return area + r * (length * angle).sum() + 4 * math.pi * r * r


def test_dilated_hull_area_is_steiners_formula_within_its_quadrature():
    a, b, c, r = 40.0, 30.0, 2.0, 5.0
    box = trimesh.creation.box((a, b, c))
    expected = 2 * (a * b + b * c + c * a) + 2 * math.pi * r * (a + b + c) + 4 * math.pi * r * r
    assert memory.dilated_hull_area(box.vertices, r) == pytest.approx(expected, rel=2e-3)
    assert memory.dilated_hull_area(box.vertices, 0.0) == pytest.approx(2 * (a * b + b * c + c * a), rel=2e-3)
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=10.0)
    assert memory.dilated_hull_area(sphere.vertices, r) == pytest.approx(4 * math.pi * (10.0 + r) ** 2, rel=0.01)
    # flat and degenerate sets: both sides of the rectangle, a segment's capsule, a point's sphere
    flat = np.array([[0, 0, 0], [10, 0, 0], [10, 5, 0], [0, 5, 0]], float)
    assert memory.dilated_hull_area(flat, r) == pytest.approx(2 * 50 + 2 * math.pi * r * 15 + 4 * math.pi * r * r,
                                                              rel=2e-3)
    segment = np.array([[0, 0, 0], [10, 0, 0]], float)
    assert memory.dilated_hull_area(segment, r) == pytest.approx(2 * math.pi * r * 10 + 4 * math.pi * r * r, rel=2e-3)
    assert memory.dilated_hull_area(np.ones((3, 3)), r) == pytest.approx(4 * math.pi * r * r)
    # a dense sphere goes through the subset of HULL_POINTS vertices and keeps its size
    dense = trimesh.creation.icosphere(subdivisions=7, radius=10.0)
    assert len(dense.vertices) > memory.HULL_POINTS
    assert memory.dilated_hull_area(dense.vertices, r) == pytest.approx(4 * math.pi * (10.0 + r) ** 2, rel=0.01)
    # random clouds, rotated, against the exact hull: round ones within 0.2%, needles (whose projected area
    # turns sharply across the plane normal to them) within 0.7%
    rng = np.random.default_rng(3)
    for stretch, tolerance in (([1, 1, 1], 2e-3), ([20, 3, 0.5], 5e-3), ([50, 1, 1], 7e-3), ([100, 0.1, 1], 7e-3)):
        for _ in range(3):
            rotation = trimesh.transformations.random_rotation_matrix(rng.random(3))[:3, :3]
            points = (rng.normal(size=(400, 3)) * stretch) @ rotation
            for radius in (0.0, 0.5, 5.0):
                assert memory.dilated_hull_area(points, radius) == pytest.approx(
                    _steiner_dilated_hull_area(points, radius), rel=tolerance)


@pytest.mark.parametrize("name", ["trimesh_teapot.stl", "fw13_mainboard_case_top_cover_202k.stl",
                                  "shymel_rpi3b_case_base.stl"])
def test_dilated_hull_area_of_real_parts_is_within_two_permille_of_the_exact_hull(name):
    from tests.conftest import real_mesh

    vertices = np.asarray(trimesh.load(real_mesh(name), force="mesh").vertices, float)
    for radius in (0.0, 10.0):
        # against the hull of all the vertices: above HULL_POINTS, the subset's hull may be a little smaller
        tolerance = 2e-3 if len(vertices) <= memory.HULL_POINTS else 1e-2
        assert memory.dilated_hull_area(vertices, radius) == pytest.approx(
            _steiner_dilated_hull_area(vertices, radius), rel=tolerance)


def test_predicted_faces_bound_a_convex_plate():
    """Calibrated on real parts, whose slits and cavities add faces, it is high for a plain plate, within 2x."""
    from varoffset_core import compute_offset

    plate = trimesh.creation.box((40.0, 30.0, 6.0))
    params = OffsetParams(resolution=48, radius_map="constant:4", postprocess=False, medial_axis=False)
    result = compute_offset(plate, params)
    predicted = memory.predicted_faces(plate.vertices, 4.0, result.grid.voxel_size)
    assert 1.0 <= predicted / len(result.mesh.faces) <= 2.0


# --- the estimate ----------------------------------------------------------------------------------------------

def test_estimate_input_per_kind_of_input(tmp_path):
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=15.0)
    t = len(mesh.faces)
    base = memory.BASELINE_BYTES
    first = base - memory.KERNELS_BYTES
    assert memory.estimate_input(mesh, base=base).peak == first + memory.PREPARE_MESH_BYTES_PER_TRIANGLE * t
    assert memory.estimate_input((mesh.vertices, mesh.faces), base=base).peak == (
        first + memory.PREPARE_MESH_BYTES_PER_TRIANGLE * t)
    assert memory.estimate_input(prepare_part(mesh), base=base).peak == first
    path = tmp_path / "s.stl"
    mesh.export(path)
    assert memory.estimate_input(path, base=base).peak == first + memory.READ_FILE_BYTES_PER_TRIANGLE[".stl"] * t
    ply = tmp_path / "s.ply"
    mesh.export(ply)
    # a PLY is read through trimesh, which an STL does not import
    with_trimesh = first + memory.TRIMESH_IMPORTS_BYTES
    assert memory.estimate_input(ply, base=base).peak == with_trimesh + memory.READ_FILE_BYTES_PER_TRIANGLE[".ply"] * t
    obj = tmp_path / "s.obj"
    mesh.export(obj)
    assert memory.estimate_input(obj, base=base).peak == with_trimesh  # triangles counted once read
    live = memory.estimate_input(path)
    assert live.base >= memory.resident_bytes() - 64 * MIB
    assert live.counts["triangles"] == t


def test_estimate_run_stages_follow_the_parameters():
    part = box_part()
    full, grid = estimate_for(part, OffsetParams(resolution=128))
    assert set(full.stages) == {"signed_distance", "medial_axis", "shape_diameter", "offset_field", "isosurface",
                                "postprocess"}
    assert all(v > full.base for v in full.stages.values())
    assert full.counts["voxels"] == grid.num_voxels
    constant, _ = estimate_for(part, OffsetParams(resolution=128, radius_map="constant:8", medial_axis=False))
    assert "shape_diameter" not in constant.stages and "medial_axis" not in constant.stages
    raw, _ = estimate_for(part, OffsetParams(resolution=128, postprocess=False))
    assert "report" in raw.stages and "postprocess" not in raw.stages
    inner, _ = estimate_for(part, OffsetParams(resolution=128, inner_offset=0.5), inner_voxels=16_000_000)
    assert inner.peak_stage == "inner_offset"
    assert inner.stages["inner_offset"] >= memory.INNER_BYTES_PER_VOXEL * 16_000_000
    finer, _ = estimate_for(part, OffsetParams(resolution=256))
    assert finer.peak > full.peak
    known = memory.estimate_run(part, grid, OffsetParams(resolution=128), OffsetParams(resolution=128).validate(),
                                faces=0)
    assert known.counts["faces"] == 0 and known.stages["postprocess"] < full.stages["postprocess"]
    assert known.only("postprocess").stages == {"postprocess": known.stages["postprocess"]}


def test_an_open_part_counts_the_winding_numbers_of_its_band():
    box = trimesh.creation.box((40.0, 30.0, 6.0))
    closed = prepare_part(box)
    # the same triangles, one moved off its neighbours by a micrometre: the box has a crack
    corners = box.triangles.copy()
    corners[-1] += (0.0, 0.0, 1e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        opened = prepare_part(trimesh.Trimesh(corners.reshape(-1, 3), np.arange(3 * len(corners)).reshape(-1, 3),
                                              process=False))
    assert closed.watertight and not opened.watertight
    params = OffsetParams(resolution=96)
    shut, grid = estimate_for(closed, params)
    gaping, _ = estimate_for(opened, params)
    extra = memory.OPEN_SIGN_BYTES_PER_VOXEL * grid.num_voxels
    assert gaping.stages["signed_distance"] - shut.stages["signed_distance"] == pytest.approx(extra, abs=2e3)
    assert gaping.stages["offset_field"] == pytest.approx(shut.stages["offset_field"], abs=2e3)


def test_kept_grids_count_after_marching_cubes_only():
    part = box_part()
    params = OffsetParams(resolution=128)
    kept, grid = estimate_for(part, params)
    lean = memory.estimate_run(part, grid, params, params.validate(), base=kept.base, keep_grids=False)
    for stage in kept.stages:
        extra = memory.KEPT_GRID_BYTES_PER_VOXEL * grid.num_voxels if stage == "postprocess" else 0
        assert kept.stages[stage] - lean.stages[stage] == pytest.approx(extra, abs=1), stage


def test_estimate_run_per_triangle_terms_dominate_a_big_input_at_a_small_grid(big_input):
    mesh, path = big_input
    part = types.SimpleNamespace(faces=mesh.faces, triangles=mesh.triangles, vertices=mesh.vertices,
                                 bounds=mesh.bounds)
    est, grid = estimate_for(part, OffsetParams(resolution=SMALL_GRID))
    t = len(mesh.faces)
    assert est.peak_stage == "signed_distance"
    assert memory.STAGE_COSTS["signed_distance"].triangle * t > 0.9 * (est.peak - est.base)
    reading = memory.estimate_input(path, base=memory.BASELINE_BYTES)
    assert reading.counts["triangles"] == t
    assert min(reading.peak, est.peak) > 0.32 * GIB  # the 0.32 GiB limit cannot hold such an input


# --- the check -------------------------------------------------------------------------------------------------

def test_check_memory_refuses_above_the_limit_and_says_what_to_do():
    est = memory.MemoryEstimate({"signed_distance": int(0.5 * GIB), "postprocess": 3 * GIB}, 300 * MIB,
                                {"triangles": 1000, "voxels": 50_000_000})
    memory.check_memory(est, 3.5)
    with pytest.raises(MemoryBudgetError) as info:
        memory.check_memory(est, 1.0, "the run")
    message = str(info.value)
    assert message.startswith("the run would need about 3.00 GiB (most in the postprocess stage; 50.0M voxels")
    assert "more than max_memory_gb 1 (1.00 GiB)" in message
    assert " — lower resolution or raise voxel_size" in message
    assert {"resolution", "voxel_size", "max_memory_gb"} <= set(info.value.mentions)
    reading = memory.MemoryEstimate({"input": 2 * GIB}, 300 * MIB, {"triangles": 2_600_000})
    with pytest.raises(MemoryBudgetError, match=r"2.6M input triangles.* — decimate the input"):
        memory.check_memory(reading, 0.32, "reading the input")


def test_default_limit_is_80_percent_of_the_available_memory(monkeypatch):
    monkeypatch.setattr(memory, "available_memory_bytes", lambda: 2 * GIB)
    monkeypatch.setattr(memory, "resident_bytes", lambda: GIB // 2)
    limit, source = memory.memory_limit(None)
    assert limit == pytest.approx(GIB // 2 + 0.8 * 2 * GIB)
    assert source == "80% of the 2.0 GiB available"
    memory.check_memory(memory.MemoryEstimate({"postprocess": 2 * GIB}, 0), None)
    with pytest.raises(MemoryBudgetError, match="more than 80% of the 2.0 GiB available"):
        memory.check_memory(memory.MemoryEstimate({"postprocess": 3 * GIB}, 0), None)


def test_the_process_figures():
    assert memory.available_memory_bytes() > 0
    assert memory.resident_bytes() > 10 * MIB
    memory.release_free_memory()
    assert memory.peak_memory_mb() * MIB >= memory.resident_bytes() - MIB
    base, later = memory.process_base_bytes()
    assert base >= memory.resident_bytes() - MIB and 0 <= later <= memory.KERNELS_BYTES + memory.COMPILE_BYTES


def test_compute_offset_refuses_before_preparing_the_input():
    from varoffset_core import compute_offset

    sphere = trimesh.creation.icosphere(subdivisions=5, radius=15.0)
    with pytest.raises(MemoryBudgetError, match="^reading the input would need"):
        compute_offset(sphere, OffsetParams(resolution=32, max_memory_gb=0.01))


def test_the_real_face_count_is_checked_before_decimation(monkeypatch):
    """A prediction that misses the marching cubes faces is caught by the check after marching cubes."""
    from varoffset_core import compute_offset

    monkeypatch.setattr(memory, "FACES_PER_AREA", 1e-9)
    costs = dict(memory.STAGE_COSTS)
    costs["postprocess"] = dataclasses.replace(costs["postprocess"], face=1e6)
    monkeypatch.setattr(memory, "STAGE_COSTS", costs)
    limit_gb = (memory.resident_bytes() + GIB) / GIB
    with pytest.raises(MemoryBudgetError, match="^post-processing the offset would need about"):
        compute_offset(trimesh.creation.box((40.0, 30.0, 6.0)), OffsetParams(resolution=48, max_memory_gb=limit_gb))


# --- runs measured from outside ------------------------------------------------------------------------------------

def test_a_million_triangles_over_the_limit_are_refused_before_they_are_read(big_input, tmp_path):
    _, path = big_input
    out = tmp_path / "o.stl"
    m = run_measured(path, "-o", out, "--resolution", SMALL_GRID, "--max-memory-gb", 0.5)
    assert m.status == measure.ERROR and m.returncode == 2, m
    assert re.match(r"varoffset: error: reading the input would need about [0-9.]+ GiB", m.message), m.message
    assert "1.3M input triangles" in m.message and " — decimate the input" in m.message
    assert m.peak_rss_mb < 320, m  # the interpreter and the libraries: the input was not read
    assert not out.exists()


def test_a_million_triangles_under_a_limit_above_the_estimate_hold_it(big_input, tmp_path):
    mesh, path = big_input
    part = types.SimpleNamespace(faces=mesh.faces, triangles=mesh.triangles, vertices=mesh.vertices,
                                 bounds=mesh.bounds)
    params = OffsetParams(resolution=SMALL_GRID)
    est, _ = estimate_for(part, params)
    reading = memory.estimate_input(path, base=memory.BASELINE_BYTES)
    need = max(est.peak, reading.peak)
    budget_gb = math.ceil(need * 1.03 / GIB * 100) / 100
    m = run_measured(path, "-o", tmp_path / "o.stl", "--resolution", SMALL_GRID, "--max-memory-gb", budget_gb)
    assert m.status == measure.OK, m
    assert m.peak_rss_mb * MIB <= memory.LIMIT_TOLERANCE * budget_gb * GIB, (m.peak_rss_mb, budget_gb)
    assert 0.75 <= need / (m.peak_rss_mb * MIB) <= 1.1, (need / MIB, m.peak_rss_mb)


def test_the_default_limit_refuses_a_grid_too_large_before_allocating_it(tmp_path):
    plate = tmp_path / "plate.stl"
    trimesh.creation.box((40.0, 30.0, 2.0)).export(plate)
    m = run_measured(plate, "-o", tmp_path / "o.stl", "--resolution", 100_000)
    assert m.status == measure.ERROR and m.returncode == 2, m
    assert "would need about" in m.message and "% of the" in m.message and "GiB available" in m.message, m.message
    assert m.peak_rss_mb < 400, m
