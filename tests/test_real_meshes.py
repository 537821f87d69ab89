"""The real meshes of ../shared/meshes (see SOURCES.md there), each with its expected outcome at resolution 128."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

from tests.conftest import assert_sound_offset, real_mesh
from varoffset_core import InputError, OffsetParams, compute_offset
from varoffset_core.mesh_input import PartScaleWarning

SOUND = [
    # (file, every part vertex inside: watertight input)
    ("shymel_rpi3b_case_base.stl", True),
    ("awg_rpi_case_main_88k.stl", False),
    ("balena_pizero_bot_case.stl", True),
    ("fw13_mainboard_case_top_cover_main.stl", True),
    ("fw13_mainboard_case_top_cover_202k.stl", True),
    ("trimesh_box.stl", True),
    ("trimesh_multibody.stl", True),
    ("trimesh_shared.stl", False),
    ("fw_expansion_card_shell_selftapping.stl", True),
    ("libigl_fandisk.off", True),
]


def _run(path, **params):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PartScaleWarning)
        return compute_offset(path, OffsetParams(resolution=128, **params))


@pytest.mark.parametrize("name,all_inside", SOUND)
def test_real_mesh_gives_a_sound_offset(name, all_inside):
    path = real_mesh(name)
    result = _run(path)
    assert_sound_offset(result, result.part.vertices, all_inside=all_inside)
    report = result.report
    assert report["output"]["watertight"]
    assert report["output"]["severed_volume"] <= 0.01 * report["output"]["volume"]
    assert report["thickness"]["median"] > 0


def test_open_mesh_is_classified_by_winding_number():
    """awg's case has 981 boundary edges; inside and outside must still be right."""
    from tests.conftest import winding_numbers_brute_force

    result = _run(real_mesh("awg_rpi_case_main_88k.stl"))
    assert result.part.boundary_edges == 981
    rng = np.random.default_rng(3)
    sdf = result.fields["part_sdf"]
    near = np.flatnonzero(np.abs(sdf.ravel()) < 3 * result.grid.voxel_size)
    probe = rng.choice(near, 300, replace=False)
    w = winding_numbers_brute_force(result.part.vertices, result.part.faces, result.grid.node_positions(probe))
    agree = (sdf.ravel()[probe] < 0) == (np.abs(w) >= 0.5)
    assert agree.mean() >= 0.99


def test_inverted_body_is_turned_outward():
    """trimesh_multibody.stl: two closed bodies wound inconsistently; both must come out with an inside."""
    result = _run(real_mesh("trimesh_multibody.stl"), radius_map="constant:0.2", medial_axis=False)
    assert result.part.n_bodies == 2
    assert result.report["input"]["flipped_bodies"] >= 1
    inside = (result.fields["part_sdf"] < 0).ravel()
    nodes = result.grid.node_positions(np.flatnonzero(inside))
    for lo, hi in result.part.body_bounds:
        within = np.all((nodes > lo) & (nodes < hi), axis=1)
        assert within.sum() > 100


@pytest.mark.parametrize("name,scale", [("trimesh_ADIS16480.stl", 1000.0), ("trimesh_featuretype.stl", 25.4)])
def test_wrong_units_warn_then_scale_fixes(name, scale, tmp_path):
    path = real_mesh(name)
    out = tmp_path / "o.stl"
    unscaled = subprocess.run([sys.executable, "-m", "varoffset_core", str(path), "-o", str(out), "--resolution",
                               "64", "--quiet"], capture_output=True, text=True, timeout=600)
    assert "--scale" in unscaled.stderr and "warning" in unscaled.stderr, unscaled.stderr
    with warnings.catch_warnings():
        warnings.simplefilter("error", PartScaleWarning)
        result = compute_offset(path, OffsetParams(resolution=128, scale=scale))
    extent = np.ptp(result.part.vertices, axis=0).max()
    assert 20 < extent < 200
    assert_sound_offset(result, result.part.vertices)


def test_teapot_gives_a_sound_offset_or_a_clear_error():
    path = real_mesh("trimesh_teapot.stl")
    try:
        result = _run(path)
    except InputError as exc:
        assert "—" in str(exc)
    else:
        assert_sound_offset(result, result.part.vertices, all_inside=False)


def test_soup_has_no_inside(tmp_path):
    path = real_mesh("trimesh_soup.stl")
    run = subprocess.run([sys.executable, "-m", "varoffset_core", str(path), "-o", str(tmp_path / "o.stl"),
                          "--quiet"], capture_output=True, text=True, timeout=600)
    assert run.returncode == 2
    last = run.stderr.strip().splitlines()[-1]
    assert last.startswith("varoffset: error:") and "no inside" in last
