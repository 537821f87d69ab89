"""The MeshLab face: the filter on a real pymeshlab MeshSet, the project script, and agreement with the core CLI."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from meshlab_plugin import LAYER_INNER, LAYER_MEDIAL, LAYER_OFFSET, apply_variable_offset  # before pymeshlab

pymeshlab = pytest.importorskip("pymeshlab")

from tests.conftest import real_mesh  # noqa: E402
from tests.fixtures import rib_section  # noqa: E402
from varoffset_core import OffsetParams, compute_offset  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RPI_CASE_NAME = "shymel_rpi3b_case_base.stl"
RESOLUTION = 96
TARGET_FACES = 20000
INNER_DEPTH = 0.5


def _rpi_case_path():
    return str(real_mesh(RPI_CASE_NAME))


def _part_set(name):
    """A MeshSet holding the part, loaded the way a MeshLab user would."""
    ms = pymeshlab.MeshSet()
    if name == "rib_section":
        mesh, _ = rib_section()
        ms.add_mesh(pymeshlab.Mesh(mesh.vertices, mesh.faces), "rib_section")
    else:
        ms.load_new_mesh(_rpi_case_path())
    return ms


def _layers_by_label(ms):
    return {layer.label(): layer.id() for layer in ms}


def _snapshot(ms):
    """Everything the filter could change in a set: layers, current layer, geometry, quality, colour."""
    layers = []
    for layer in ms:
        layers.append((layer.id(), layer.label(), layer.vertex_number(), layer.face_number(),
                       layer.has_vertex_scalar(), layer.has_vertex_color(),
                       float(np.abs(layer.vertex_matrix()).sum()),
                       float(layer.vertex_scalar_array().sum()) if layer.has_vertex_scalar() else None,
                       float(layer.vertex_color_matrix().sum()) if layer.has_vertex_color() else None))
    return ms.mesh_number(), (ms.current_mesh_id() if ms.mesh_number() else None), layers


def _run_core_cli(path, out, *options):
    subprocess.run([sys.executable, "-m", "varoffset_core", path, "-o", str(out), "--quiet", *options],
                   check=True, cwd=REPO, env={**os.environ, "PYTHONPATH": REPO})
    return trimesh.load(str(out), process=False)


def _symmetric_hausdorff(vertices_a, faces_a, vertices_b, faces_b, voxel_size):
    """Largest distance between two surfaces (mm), sampled both ways at vertices and on faces."""
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.asarray(vertices_a, np.float64), np.asarray(faces_a, np.int32)))
    ms.add_mesh(pymeshlab.Mesh(np.asarray(vertices_b, np.float64), np.asarray(faces_b, np.int32)))
    distances = []
    for sampled, target in ((0, 1), (1, 0)):
        found = ms.get_hausdorff_distance(sampledmesh=sampled, targetmesh=target, samplevert=True, sampleface=True,
                                          samplenum=100000, maxdist=pymeshlab.PureValue(10 * voxel_size))
        distances.append(found["max"])
    return max(distances)


@pytest.fixture(scope="module", params=["rib_section", "rpi_case"])
def filtered(request):
    """The filter applied to a part: (name, set, offset id, input id, input vertices, input faces)."""
    ms = _part_set(request.param)
    input_id = ms.current_mesh_id()
    vertices, faces = ms.current_mesh().vertex_matrix().copy(), ms.current_mesh().face_matrix().copy()
    offset_id = apply_variable_offset(ms, resolution=RESOLUTION, target_faces=TARGET_FACES,
                                      inner_offset=INNER_DEPTH)
    return request.param, ms, offset_id, input_id, vertices, faces


def test_filter_adds_the_layers_and_leaves_the_offset_current(filtered):
    name, ms, offset_id, input_id, _, _ = filtered
    labels = _layers_by_label(ms)
    assert labels[LAYER_OFFSET] == offset_id
    assert {LAYER_INNER, LAYER_MEDIAL} <= set(labels)
    assert ms.mesh_number() == 4
    assert ms.current_mesh_id() == offset_id
    assert ms.mesh(labels[LAYER_MEDIAL]).face_number() == 0 < ms.mesh(labels[LAYER_MEDIAL]).vertex_number()


def test_offset_layer_is_one_closed_two_manifold_surface_without_crossings(filtered):
    _, ms, offset_id, _, _, _ = filtered
    ms.set_current_mesh(offset_id)
    topology = ms.get_topological_measures()
    assert topology["boundary_edges"] == 0
    assert topology["is_mesh_two_manifold"]
    assert topology["non_two_manifold_edges"] == 0 and topology["non_two_manifold_vertices"] == 0
    assert topology["connected_components_number"] == 1
    assert ms.current_mesh().face_number() <= TARGET_FACES * 1.05
    ms.compute_selection_by_self_intersections_per_face()
    assert ms.current_mesh().selected_face_number() == 0
    ms.set_selection_none()


def test_offset_layer_contains_the_input_and_the_inner_layer_lies_inside_it(filtered):
    _, ms, offset_id, input_id, vertices, _ = filtered
    offset = ms.mesh(offset_id)
    solid = trimesh.Trimesh(offset.vertex_matrix(), offset.face_matrix(), process=False)
    assert solid.is_volume
    assert solid.contains(vertices).all()
    inner = ms.mesh(_layers_by_label(ms)[LAYER_INNER])
    part = trimesh.Trimesh(ms.mesh(input_id).vertex_matrix(), ms.mesh(input_id).face_matrix(), process=False)
    inner_points = inner.vertex_matrix()
    depth = trimesh.proximity.signed_distance(part, inner_points[:: max(1, len(inner_points) // 2000)])
    assert np.median(depth) == pytest.approx(INNER_DEPTH, abs=0.25)  # trimesh: positive inside the part


@pytest.fixture(scope="module")
def core_raw(filtered):
    """The core alone on the same vertices and options, without post-processing."""
    _, _, _, _, vertices, faces = filtered
    return compute_offset((vertices, faces), OffsetParams(resolution=RESOLUTION, target_faces=TARGET_FACES,
                                                          inner_offset=INNER_DEPTH, postprocess=False))


def test_input_layer_quality_is_the_core_thickness(filtered, core_raw):
    _, ms, _, input_id, vertices, faces = filtered
    layer = ms.mesh(input_id)
    assert layer.has_vertex_scalar() and layer.has_vertex_color()
    core = core_raw
    expected = core.thickness_at(vertices)
    np.testing.assert_allclose(layer.vertex_scalar_array(), expected, rtol=1e-9, atol=1e-9)
    colors = layer.vertex_color_matrix()
    thinnest, thickest = np.argmin(expected), np.argmax(expected)
    assert colors[thinnest, 0] > colors[thinnest, 2] and colors[thickest, 2] > colors[thickest, 0]


def test_medial_axis_layer_is_the_cut_at_its_world_positions(filtered, core_raw):
    name, ms, _, _, _, _ = filtered
    medial = ms.mesh(_layers_by_label(ms)[LAYER_MEDIAL])
    points, distance = medial.vertex_matrix(), medial.vertex_scalar_array()
    grid = core_raw.grid
    slit = grid.index_to_world(np.argwhere(core_raw.fields["medial_axis"]))
    np.testing.assert_allclose(np.sort(points, axis=0), np.sort(slit, axis=0), atol=1e-9)
    index = grid.world_to_index(points)
    np.testing.assert_allclose(index, np.round(index), atol=1e-6)  # voxel nodes: origin + voxel_size * ijk
    nearest_cut = core_raw.report["medial"]["min_distance"] - grid.voxel_size  # the clamp, less the wall repair
    assert (distance >= nearest_cut - 1e-5).all()
    assert np.median(distance) > 2 * nearest_cut
    if name != "rib_section":
        return
    _, info = rib_section()
    above_corners = info["plate"] + max(info["gaps"]) / 2 + grid.voxel_size  # the axis forks towards the corners
    between_ribs = (points[:, 2] > above_corners) & (points[:, 2] < info["plate"] + info["height"] - grid.voxel_size) \
        & (points[:, 0] > info["ribs"][0][1]) & (points[:, 0] < info["ribs"][-1][0])
    assert between_ribs.sum() > 100
    centres = np.asarray(info["gap_centres"])
    off_centre = np.abs(points[between_ribs, 0, None] - centres[None, :]).min(axis=1)
    assert off_centre.max() <= 1.5 * grid.voxel_size  # one voxel layer, stair-connected


def test_filter_matches_the_core_command_line(filtered, core_raw, tmp_path):
    name, ms, offset_id, input_id, vertices, faces = filtered
    if name == "rib_section":
        path = tmp_path / "rib_section.stl"
        trimesh.Trimesh(vertices, faces, process=False).export(path)
    else:
        path = _rpi_case_path()
    core = _run_core_cli(str(path), tmp_path / "core.ply", "--resolution", str(RESOLUTION),
                         "--target-faces", str(TARGET_FACES), "--inner-offset", str(INNER_DEPTH),
                         "--inner-output", str(tmp_path / "inner.ply"))
    offset = ms.mesh(offset_id)
    ms.set_current_mesh(offset_id)
    volume = ms.get_geometric_measures()["mesh_volume"]
    assert volume == pytest.approx(core.volume, rel=0.01)
    voxel_size = core_raw.grid.voxel_size
    distance = _symmetric_hausdorff(offset.vertex_matrix(), offset.face_matrix(), core.vertices, core.faces,
                                    voxel_size)
    assert distance < voxel_size
    print(f"{name}: volume {volume:.1f} vs {core.volume:.1f} mm³ ({100 * (volume / core.volume - 1):+.3f}%), "
          f"Hausdorff {distance:.3f} mm = {distance / voxel_size:.2f} voxel")


def test_script_writes_a_project_that_loads_back_with_every_layer(tmp_path):
    mesh, _ = rib_section()
    part = tmp_path / "rib.stl"
    mesh.export(part)
    project = tmp_path / "out" / "rib.mlp"
    project.parent.mkdir()
    offset_file = tmp_path / "rib_offset.ply"
    done = subprocess.run([sys.executable, "-m", "meshlab_plugin", str(part), "--project", str(project),
                           "--output", str(offset_file), "--resolution", "64", "--inner-offset", "0.5", "--quiet"],
                          cwd=tmp_path, env={**os.environ, "PYTHONPATH": REPO}, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    loaded = pymeshlab.MeshSet()
    loaded.load_project(str(project))
    labels = _layers_by_label(loaded)
    assert set(labels) == {"rib.stl", LAYER_OFFSET, LAYER_INNER, LAYER_MEDIAL}
    assert sorted(os.listdir(project.parent)) == sorted(
        ["rib.mlp", "rib_part.ply", f"rib_{LAYER_OFFSET}.ply", f"rib_{LAYER_INNER}.ply", f"rib_{LAYER_MEDIAL}.ply"])
    part_layer = loaded.mesh(labels["rib.stl"])
    assert part_layer.has_vertex_scalar() and part_layer.has_vertex_color()
    assert 1.5 < np.median(part_layer.vertex_scalar_array()) < 2.5  # 2 mm ribs and plate
    offset = loaded.mesh(labels[LAYER_OFFSET])
    alone = trimesh.load(str(offset_file), process=False)
    assert offset.face_number() == len(alone.faces) > 1000
    np.testing.assert_allclose(np.sort(offset.vertex_matrix(), axis=0), np.sort(alone.vertices, axis=0), atol=1e-5)
    assert loaded.mesh(labels[LAYER_MEDIAL]).vertex_number() > 0


@pytest.mark.parametrize("arguments, message", [
    (["--resolution", "4"], "--resolution must be at least 16"),
    (["--project", "out.obj"], "--project"),
    (["--radius-map", "wobbly"], "radius"),
])
def test_script_errors_are_one_line_with_exit_code_2(tmp_path, arguments, message):
    mesh, _ = rib_section()
    part = tmp_path / "rib.stl"
    mesh.export(part)
    done = subprocess.run([sys.executable, "-m", "meshlab_plugin", str(part), *arguments], cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": REPO}, capture_output=True, text=True)
    assert done.returncode == 2
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("meshlab_plugin: error: ") and " — " in last and message in last
    assert not list(tmp_path.glob("*.mlp"))


def test_script_refuses_a_point_cloud(tmp_path):
    cloud = tmp_path / "cloud.ply"
    trimesh.PointCloud(np.random.default_rng(0).random((50, 3)) * 20).export(cloud)
    done = subprocess.run([sys.executable, "-m", "meshlab_plugin", str(cloud)], cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": REPO}, capture_output=True, text=True)
    assert done.returncode == 2
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("meshlab_plugin: error: ") and "point cloud" in last
    assert not list(tmp_path.glob("*.mlp"))


class _Stop(Exception):
    pass


def _stop_at(stage_wanted, fraction_wanted=0.0):
    def progress(stage, fraction):
        if stage == stage_wanted and fraction >= fraction_wanted:
            raise _Stop(stage)
    return progress


def test_invalid_input_leaves_the_set_as_it_was():
    empty = pymeshlab.MeshSet()
    with pytest.raises(ValueError, match="holds no mesh — load"):
        apply_variable_offset(empty, resolution=64)
    assert empty.mesh_number() == 0

    ms = _part_set("rib_section")
    ms.add_mesh(pymeshlab.Mesh(np.random.default_rng(1).random((40, 3)) * 30), "scan")
    before = _snapshot(ms)
    with pytest.raises(ValueError, match="point cloud without faces, .* — make the current layer"):
        apply_variable_offset(ms, resolution=64)
    assert _snapshot(ms) == before

    ms.set_current_mesh(0)
    before = _snapshot(ms)
    cases = [({"resolution": 4}, "at least 16"), ({"resolutoin": 64}, "unknown parameter"),
             ({"radius_map": "constant:-1"}, "radius"), ({"target_faces": 0}, "positive integer")]
    for params, message in cases:
        with pytest.raises(ValueError, match=message):
            apply_variable_offset(ms, **params)
        assert _snapshot(ms) == before

    soup = np.random.default_rng(2).random((30, 3, 3)) * 20
    ms.add_mesh(pymeshlab.Mesh(soup.reshape(-1, 3), np.arange(90).reshape(-1, 3)), "soup")
    before = _snapshot(ms)
    with pytest.raises(ValueError, match="triangle soup"):
        apply_variable_offset(ms, resolution=64)
    assert _snapshot(ms) == before


@pytest.mark.parametrize("stage, fraction", [("isosurface", 0.0), ("postprocess", 0.6)])
def test_cancelling_leaves_the_set_as_it_was(stage, fraction):
    ms = _part_set("rib_section")
    before = _snapshot(ms)
    with pytest.raises(_Stop):
        apply_variable_offset(ms, resolution=64, progress=_stop_at(stage, fraction))
    assert _snapshot(ms) == before


def test_a_failure_while_adding_layers_removes_the_ones_added(monkeypatch):
    ms = _part_set("rib_section")
    before = _snapshot(ms)
    add_mesh = pymeshlab.MeshSet.add_mesh

    def add_mesh_failing_at_the_medial_axis(self, mesh, mesh_name="", set_as_current=True):
        if mesh_name == LAYER_MEDIAL:
            raise MemoryError("no room for the medial_axis layer")
        return add_mesh(self, mesh, mesh_name, set_as_current)

    monkeypatch.setattr(pymeshlab.MeshSet, "add_mesh", add_mesh_failing_at_the_medial_axis)
    with pytest.raises(MemoryError, match="medial_axis"):
        apply_variable_offset(ms, resolution=64, inner_offset=INNER_DEPTH, postprocess=False)
    assert _snapshot(ms) == before
