"""The Python API: parameters, progress and cancellation, inner offset, and what the core must not import."""

import json
import pickle
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from varoffset_core import Cancelled, OffsetParams, ParameterError, compute_offset
from varoffset_core.errors import with_flags


INVALID = [dict(resolution=0), dict(resolution=8.5), dict(resolution=True), dict(resolution=48.0),
           dict(resolution=15), dict(resolution="64"), dict(voxel_size=-1.0), dict(voxel_size=float("nan")),
           dict(voxel_size=float("inf")), dict(rays=0), dict(rays=1001), dict(rays=np.float64(3)),
           dict(target_faces=-5), dict(target_faces=99), dict(max_error=0.0), dict(smooth_iterations=-1),
           dict(smooth_iterations=101), dict(smooth_iterations=10 ** 6), dict(inner_offset=0.0), dict(scale=0.0),
           dict(scale=float("nan")), dict(scale=True), dict(max_memory_gb=-1.0), dict(max_memory_gb=float("inf")),
           dict(medial_threshold=0.5), dict(medial_threshold=0.0), dict(medial_threshold=-7.0),
           dict(medial_threshold=float("nan")), dict(medial_min_distance=-1.0), dict(medial_axis="no"),
           dict(medial_axis=0), dict(stair_connect=None), dict(postprocess="False"), dict(radius_map="nonsense"),
           dict(radius_map=3), dict(min_offset=-2.0), dict(max_offset=float("nan")),
           dict(min_offset=8.0, max_offset=4.0)]


@pytest.mark.parametrize("kwargs", INVALID, ids=[repr(k) for k in INVALID])
def test_invalid_params(kwargs):
    """Each bad value is a ParameterError that names the parameter first, says what to do and names no flag."""
    with pytest.raises(ParameterError) as raised:
        OffsetParams(**kwargs)
    message = str(raised.value)
    assert raised.value.parameter in kwargs and message.startswith(raised.value.parameter)
    assert " — " in message and "--" not in message
    with pytest.raises(ParameterError):
        OffsetParams.from_mapping(kwargs)


def test_numbers_of_numpy_types_are_taken_and_stored_plain():
    params = OffsetParams(resolution=np.int64(48), rays=np.uint8(10), scale=np.float32(2.0), voxel_size=np.int32(1),
                          medial_threshold=np.float64(-1), medial_axis=np.bool_(False), max_memory_gb=4)
    values = params.as_dict()
    assert values["resolution"] == 48 and type(values["resolution"]) is int and type(values["rays"]) is int
    assert type(values["scale"]) is float and type(values["voxel_size"]) is float
    assert values["medial_axis"] is False and type(values["max_memory_gb"]) is float
    json.dumps(values)


def test_every_field_has_a_stated_range():
    from dataclasses import fields

    from varoffset_core.params import RANGES

    assert set(RANGES) == {f.name for f in fields(OffsetParams)}
    assert RANGES["smooth_iterations"].text() == "an integer from 0 to 100"
    assert RANGES["rays"].text() == "an integer from 1 to 1000"
    assert RANGES["target_faces"].text() == "an integer of at least 100"
    assert RANGES["resolution"].high is None  # bounded by the memory estimate only
    OffsetParams(resolution=4096, rays=1000, smooth_iterations=100, target_faces=100, medial_threshold=-6.0)


def test_from_mapping_names_unknown_fields():
    with pytest.raises(ParameterError, match="radius_mapp"):
        OffsetParams.from_mapping({"radius_mapp": "paper"})
    with pytest.raises(ParameterError, match="^medial_axis must be True or False, got 'no'"):
        OffsetParams.from_mapping({"medial_axis": "no"})
    with pytest.raises(ParameterError, match="^params must be a mapping") as raised:
        OffsetParams.from_mapping([("resolution", 64)])
    assert raised.value.parameter == "params"


def test_parameter_errors_keep_their_parameter_through_pickling_and_flags():
    exc = ParameterError("voxel_size must be above 0 mm — raise resolution", parameter="voxel_size",
                         mentions=("resolution",))
    again = pickle.loads(pickle.dumps(exc))
    assert type(again) is ParameterError and str(again) == str(exc)
    assert again.parameter == "voxel_size" and again.mentions == ("voxel_size", "resolution")
    assert with_flags(str(exc), exc.mentions) == "--voxel-size must be above 0 mm — raise --resolution"
    assert with_flags("scale (not --scale) and rescale", ("scale",)) == "--scale (not --scale) and rescale"


def test_compute_offset_takes_a_mapping_and_refuses_other_params():
    plate = trimesh.creation.box((30, 20, 3))
    result = compute_offset(plate, {"resolution": 32, "radius_map": "constant:6", "medial_axis": False})
    assert result.report["params"]["resolution"] == 32 and result.mesh.is_watertight
    for bad in ("resolution=24", 24, [("resolution", 24)]):
        with pytest.raises(ParameterError, match="^params must be an OffsetParams or a mapping") as raised:
            compute_offset(plate, bad)
        assert raised.value.parameter == "params"
    with pytest.raises(ParameterError, match="^medial_axis"):
        compute_offset(plate, {"medial_axis": "no"})


@pytest.mark.parametrize("vertices,faces,parameter", [
    (np.zeros((8, 2)), np.zeros((4, 3), int), "vertices"),
    (np.full((8, 3), "1.0"), np.zeros((4, 3), int), "vertices"),
    (trimesh.creation.box().vertices, trimesh.creation.box().faces.astype(float), "faces"),
    (trimesh.creation.box().vertices, trimesh.creation.box().faces + 8, "faces"),
    (trimesh.creation.box().vertices * np.nan, trimesh.creation.box().faces, "vertices"),
])
def test_compute_offset_checks_its_arrays(vertices, faces, parameter):
    from varoffset_core import InputError

    with pytest.raises(InputError) as raised:
        compute_offset((vertices, faces), OffsetParams(resolution=24))
    assert raised.value.parameter == parameter and str(raised.value).startswith(parameter)


def test_a_radius_or_voxel_too_large_for_the_part_says_so():
    """constant:1e9 used to end as 'no grid node lies inside'; now the radius is named, before the work."""
    cube = trimesh.creation.box((10, 10, 10))
    with pytest.raises(ParameterError, match=r"^radius_map gives radii up to 1e\+09 mm, too large for") as raised:
        compute_offset(cube, OffsetParams(resolution=32, radius_map="constant:1e9"))
    assert raised.value.parameter == "radius_map" and "raise resolution to" in str(raised.value)
    with pytest.raises(ParameterError, match="^voxel_size 20 mm is too large for") as raised:
        compute_offset(cube, OffsetParams(voxel_size=20.0, radius_map="constant:2"))
    assert raised.value.parameter == "voxel_size"


def test_progress_is_reported_and_raising_cancels():
    plate = trimesh.creation.box((30, 20, 2))
    seen = []
    compute_offset(plate, OffsetParams(resolution=48), progress=lambda stage, f: seen.append((stage, f)))
    stages = [s for s, _ in seen]
    for stage in ("signed_distance", "medial_axis", "shape_diameter", "offset_field", "isosurface", "postprocess"):
        assert stage in stages
    assert all(0.0 <= f <= 1.0 for _, f in seen)

    def cancel(stage, fraction):
        if stage == "shape_diameter":
            raise Cancelled("stop")

    with pytest.raises(Cancelled):
        compute_offset(plate, OffsetParams(resolution=48), progress=cancel)


def test_inner_offset_depth_and_thickness_cap():
    slab = trimesh.creation.box((40, 40, 4.0))
    result = compute_offset(slab, OffsetParams(resolution=96, inner_offset=1.0, radius_map="constant:4"))
    inner = result.inner_mesh
    assert inner.is_watertight
    middle = np.linalg.norm(inner.vertices[:, :2], axis=1) < 10
    assert np.allclose(np.abs(inner.vertices[middle, 2]), 2.0 - 1.0, atol=0.25 * result.grid.voxel_size)
    thin = trimesh.creation.box((40, 40, 1.5))
    capped = compute_offset(thin, OffsetParams(resolution=96, inner_offset=1.0, radius_map="constant:4")).inner_mesh
    middle = np.linalg.norm(capped.vertices[:, :2], axis=1) < 10
    assert np.allclose(np.abs(capped.vertices[middle, 2]), 0.75 - 0.4 * 1.5, atol=0.05)


def test_thickness_at_surface_points():
    plate = trimesh.creation.box((40, 30, 3.0))
    result = compute_offset(plate, OffsetParams(resolution=64))
    assert np.allclose(result.thickness_at([[0, 0, 1.5], [5, 5, -1.5]]), 3.0, atol=0.1)
    assert np.allclose(result.thickness_at(np.array([0, 0, 1.5], np.float32)), 3.0, atol=0.1)
    for bad, text in ((np.zeros((2, 2)), r"must have shape \(n, 3\) or \(3,\), got \(2, 2\)"),
                      ([[0, 0, np.nan]], "has 1 point"), ([[0, 0, np.inf], [0, 0, 0]], "has 1 point.* NaN or infinite"),
                      ([["a", "b", "c"]], "must be real numbers"), ([[0, 0, 0], [1, 2]], "is not a rectangular array")):
        with pytest.raises(ParameterError, match="^points " + text) as raised:
            result.thickness_at(bad)
        assert raised.value.parameter == "points"


def test_core_imports_no_host_application():
    code = ("import sys, varoffset_core, varoffset_core.pipeline, varoffset_core.cli;"
            "bad=[m for m in sys.modules if m.split('.')[0] in ('FreeCAD','FreeCADGui','PySide','PySide2','PySide6',"
            "'PyQt5','PyQt6','pymeshlab')]; print(bad); sys.exit(1 if bad else 0)")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr


def test_constant_map_takes_samples_only_when_asked():
    """A constant radius map needs no thickness: the run takes no surface samples and casts no rays (the report
    says so), yet ``fields`` still gives the samples on the part's surface with the constant radius, and
    ``thickness_at`` still measures the plate."""
    import varoffset_core.pipeline as pipeline

    plate = trimesh.creation.box((40, 30, 3.0))
    calls = []
    real = pipeline.sample_surface_on_grid_lines
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(pipeline, "sample_surface_on_grid_lines", lambda *a: calls.append(1) or real(*a))
        result = compute_offset(plate, OffsetParams(resolution=48, radius_map="constant:4", medial_axis=False))
        assert calls == [] and result.report["thickness"]["samples"] is None
        assert result.report["radius"]["min"] == result.report["radius"]["max"] == 4.0
        fields = result.fields
        assert calls == [1]
    assert len(fields["samples"]) > 1000 and np.all(fields["radius"] == 4.0) and np.isnan(fields["thickness"]).all()
    distance = np.abs(trimesh.proximity.signed_distance(plate, fields["samples"][::25]))
    assert distance.max() < 1e-6
    assert np.allclose(result.thickness_at([[0, 0, 1.5]]), 3.0, atol=0.1)
    assert result.fields["thickness"].shape == fields["radius"].shape


def test_a_grid_too_coarse_for_the_radius_is_warned_about_before_the_work():
    def stop(stage, fraction):
        if stage in ("medial_axis", "offset_field"):
            raise Cancelled("stop")

    from varoffset_core.pipeline import CoarseGridWarning

    cube = trimesh.creation.box((100, 100, 100))
    with pytest.warns(CoarseGridWarning, match="raise resolution") as seen, pytest.raises(Cancelled):
        compute_offset(cube, OffsetParams(resolution=32, radius_map="constant:4"), progress=stop)
    warning = seen[0].message
    assert "--" not in str(warning) and warning.mentions == ("resolution", "voxel_size")
    with pytest.warns(CoarseGridWarning), pytest.raises(Cancelled):
        compute_offset(cube, OffsetParams(resolution=32, radius_map="constant:4", medial_axis=False), progress=stop)


def test_samples_come_back_with_the_normals_the_run_let_go():
    """The run drops the samples' normals after the shape diameter (they are the hit triangles' normals):
    ``surface_samples()`` and ``fields`` give them back equal to a fresh sampling's, one per sample."""
    from varoffset_core.surface_samples import sample_surface_on_grid_lines

    plate = trimesh.creation.box((40, 30, 3.0))
    result = compute_offset(plate, OffsetParams(resolution=48))
    fresh = sample_surface_on_grid_lines(result.part.triangles, result.part.face_normals, result.grid)
    samples = result.surface_samples()
    assert samples.normals is not None and samples.normals.dtype == np.float64
    for name in ("points", "normals", "face", "axis", "line"):
        assert np.array_equal(getattr(samples, name), getattr(fresh, name)), name
    assert np.array_equal(result.fields["normals"], fresh.normals)
    assert np.allclose(np.linalg.norm(result.fields["normals"], axis=1), 1.0)
