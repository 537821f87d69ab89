"""The Python API: parameters, progress and cancellation, inner offset, and what the core must not import."""

import subprocess
import sys

import numpy as np
import pytest
import trimesh

from varoffset_core import Cancelled, OffsetParams, ParameterError, compute_offset


@pytest.mark.parametrize("kwargs", [dict(resolution=0), dict(resolution=8.5), dict(resolution=True),
                                    dict(voxel_size=-1.0), dict(rays=0), dict(target_faces=-5),
                                    dict(max_error=0.0), dict(smooth_iterations=-1), dict(inner_offset=0.0),
                                    dict(scale=0.0), dict(max_memory_gb=-1.0), dict(medial_threshold=0.5),
                                    dict(medial_min_distance=-1.0), dict(radius_map="nonsense"),
                                    dict(min_offset=-2.0), dict(min_offset=8.0, max_offset=4.0)])
def test_invalid_params(kwargs):
    with pytest.raises(ParameterError):
        OffsetParams(**kwargs)


def test_from_mapping_names_unknown_fields():
    with pytest.raises(ParameterError, match="radius_mapp"):
        OffsetParams.from_mapping({"radius_mapp": "paper"})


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
    with pytest.warns(CoarseGridWarning, match="--resolution"), pytest.raises(Cancelled):
        compute_offset(cube, OffsetParams(resolution=32, radius_map="constant:4"), progress=stop)
    with pytest.warns(CoarseGridWarning), pytest.raises(Cancelled):
        compute_offset(cube, OffsetParams(resolution=32, radius_map="constant:4", medial_axis=False), progress=stop)

