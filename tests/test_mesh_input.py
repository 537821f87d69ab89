"""Reading and preparing the part: file formats and their packages, STEP faces without triangles, what is not
a file, the part's size, the API's arrays, vertex merging and the unit warnings."""

import io
import os
import sys
import warnings
import zipfile

import numpy as np
import pytest
import trimesh

from varoffset_core import mesh_input
from varoffset_core.errors import InputError, ParameterError
from varoffset_core.mesh_input import (FILE_UNITS_PREFIX, PartScaleWarning, load_part_file, merge_coincident_vertices,
                                       mesh_from_arrays, prepare_part)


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


def _three_mf(path, mesh, unit=None):
    """Write ``mesh`` as 3MF through trimesh (always millimetres), then set the model's unit attribute."""
    data = mesh.export(file_type="3mf")
    if unit is not None:
        with zipfile.ZipFile(io.BytesIO(data)) as source, zipfile.ZipFile(path, "w") as target:
            for item in source.infolist():
                content = source.read(item)
                if item.filename.lower() == "3d/3dmodel.model":
                    text = content.decode()
                    assert 'unit="millimeter"' in text
                    content = text.replace('unit="millimeter"', f'unit="{unit}"', 1).encode()
                target.writestr(item, content)
    else:
        path.write_bytes(data)
    return path


def test_3mf_is_read_and_offset(tmp_path):
    """3MF reads with the declared dependencies (lxml, networkx) and goes through the whole pipeline."""
    from varoffset_core import OffsetParams, compute_offset

    path = _three_mf(tmp_path / "plate.3mf", trimesh.creation.box((20, 16, 4)))
    mesh, units = load_part_file(path)
    assert units == FILE_UNITS_PREFIX + "3MF: millimeter)" and np.allclose(np.ptp(mesh.vertices, axis=0), (20, 16, 4))
    result = compute_offset(path, OffsetParams(resolution=32, radius_map="constant:3", medial_axis=False))
    assert result.mesh.is_watertight and result.report["input"]["units"] == units
    assert np.allclose(np.ptp(result.mesh.vertices, axis=0), (26, 22, 10), atol=2 * result.grid.voxel_size)


def test_3mf_in_inches_comes_out_25_4_times_larger(tmp_path):
    path = _three_mf(tmp_path / "inch.3mf", trimesh.creation.box((2, 1, 0.5)), unit="inch")
    mesh, units = load_part_file(path)
    assert units == FILE_UNITS_PREFIX + "3MF: inch)"
    assert np.allclose(np.ptp(mesh.vertices, axis=0), (50.8, 25.4, 12.7))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        part = prepare_part(mesh, units=units)
    assert np.allclose(np.ptp(part.vertices, axis=0), (50.8, 25.4, 12.7))
    with pytest.warns(PartScaleWarning, match="multiplies them again") as seen:
        prepare_part(mesh, scale=25.4, units=units)
    assert seen[0].message.mentions == ("scale",)
    bad = _three_mf(tmp_path / "furlong.3mf", trimesh.creation.box((2, 1, 0.5)), unit="furlong")
    with pytest.raises(InputError, match="unknown units 'furlong'"):
        load_part_file(bad)


def test_a_missing_optional_package_is_named_with_its_install_command(tmp_path, monkeypatch):
    """Not the file's fault: the message names the package and the pip command, not 'a valid mesh'."""
    path = _three_mf(tmp_path / "plate.3mf", trimesh.creation.box((20, 16, 4)))
    step = tmp_path / "part.step"
    step.write_text("ISO-10303-21;\n")
    with monkeypatch.context() as patch:
        patch.setitem(sys.modules, "lxml", None)
        patch.setitem(sys.modules, "lxml.etree", None)
        with pytest.raises(InputError, match=r"3MF needs the Python package lxml.*— install it: pip install lxml") \
                as raised:
            load_part_file(path)
        assert "valid" not in str(raised.value)
    with monkeypatch.context() as patch:
        patch.setitem(sys.modules, "build123d", None)
        with pytest.raises(InputError, match=r"STEP needs the Python package build123d.*pip install 'varoffset\[step\]'"):
            load_part_file(step)

    def needs_a_module(*args, **kwargs):
        raise ModuleNotFoundError("No module named 'fancy_codec'", name="fancy_codec")

    obj = tmp_path / "part.obj"
    trimesh.creation.box((5, 5, 5)).export(obj)
    monkeypatch.setattr(trimesh, "load", needs_a_module)
    with pytest.raises(InputError, match="OBJ needs the Python package fancy_codec.*pip install fancy_codec"):
        load_part_file(obj)


def test_what_is_not_a_regular_file_is_said_so(tmp_path):
    folder = tmp_path / "folder.stl"
    folder.mkdir()
    fifo = tmp_path / "pipe.stl"
    os.mkfifo(fifo)
    cases = [(folder, "a folder"), (fifo, "a FIFO")]
    if os.path.exists("/dev/zero"):
        cases.append(("/dev/zero", "a character device"))
    for path, kind in cases:
        with pytest.raises(InputError, match=f"is not a regular file \\({kind}\\) — give a mesh or STEP file"):
            load_part_file(path)
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match="is empty"):
        load_part_file(empty)
    with pytest.raises(InputError, match="does not exist"):
        load_part_file(tmp_path / "missing.stl")


@pytest.mark.parametrize("factor,what", [(1e30, "too far for the grid"), (1e8, "too large for the grid"),
                                         (1e-30, "too small for the grid"), (1e306, "too large for floating")])
def test_a_part_too_large_or_too_small_for_the_grid_says_so(factor, what):
    """1e30 coordinates used to be reported as 'only degenerate triangles' (the merge's integer keys overflowed)."""
    box = trimesh.creation.box((10, 10, 10))
    scale = 1000.0 if factor == 1e306 else 1.0
    with pytest.raises(InputError, match=what) as raised:
        prepare_part(trimesh.Trimesh(box.vertices * factor, box.faces, process=False), scale=scale)
    message = str(raised.value)
    assert "degenerate" not in message and "— check its units" in message and "scale" in message
    assert raised.value.mentions == ("scale",) and "--" not in message
    far_but_in_range = prepare_part(trimesh.Trimesh(box.vertices + 1e8, box.faces, process=False))
    assert np.allclose(np.ptp(far_but_in_range.vertices, axis=0), 10.0)


def test_scale_is_checked_as_a_parameter():
    box = trimesh.creation.box((10, 10, 10))
    for bad in (0.0, -1.0, float("nan"), float("inf"), "2", True):
        with pytest.raises(ParameterError, match="^scale must be a number above 0") as raised:
            prepare_part(box, scale=bad)
        assert raised.value.parameter == "scale"
    assert np.isclose(np.ptp(prepare_part(box, scale=np.float32(2.0)).vertices[:, 0]), 20.0)


@pytest.mark.parametrize("vertices,faces,parameter,text", [
    (np.zeros((4, 2)), [[0, 1, 2]], "vertices", r"^vertices must be an \(n, 3\) array"),
    (np.array([["0", "0", "0"]] * 3), [[0, 1, 2]], "vertices", "^vertices must be real numbers, got an array of str"),
    ([[0, 0, 0], [1, 0], [0, 1, 0]], [[0, 1, 2]], "vertices", "^vertices is not a rectangular array"),
    (np.eye(3), np.array([[0.0, 1.0, 2.0]]), "faces", "^faces must be integer vertex indices, got an array of floats"),
    (np.eye(3), np.array([[0, 1]]), "faces", r"^faces must be an \(m, 3\) array"),
    (np.eye(3), np.array([[0, 1, 3]]), "faces", "^faces index vertices 0 to 3, outside 0 to 2"),
    (np.eye(3), np.array([[-1, 1, 2]]), "faces", "outside 0 to 2"),
    (np.array([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]]), [[0, 1, 2]], "vertices", "^vertices has 1 vertex"),
    (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=complex), [[0, 1, 2]], "vertices", "complex"),
    (np.eye(3), np.array([[True, False, True]]), "faces", "booleans"),
])
def test_invalid_arrays(vertices, faces, parameter, text):
    with pytest.raises(InputError, match=text) as raised:
        mesh_from_arrays(vertices, faces)
    assert raised.value.parameter == parameter and "—" in str(raised.value)


def test_arrays_of_any_real_and_integer_dtype_are_taken():
    box = trimesh.creation.box((10, 10, 10))
    mesh = mesh_from_arrays(box.vertices.astype(np.float32), box.faces.astype(np.uint16))
    assert mesh.vertices.dtype == np.float64 and mesh.faces.dtype == np.int64
    spare = np.vstack([box.vertices, [[np.nan, 0, 0]]])
    assert len(mesh_from_arrays(spare, box.faces).vertices) == 9  # an unused NaN vertex is harmless


def _notched_box_step(path):
    """A 10 mm box with a 0.008 mm cube notched out of a corner (three faces far below the 0.01 mm tolerance)."""
    from build123d import Box, Pos, export_step

    export_step(Box(10, 10, 10) - Pos(5, 5, 5) * Box(0.008, 0.008, 0.008), str(path))
    return path


def _untriangulated(monkeypatch, which, times=None):
    """Make OCCT's triangulation of the faces ``which(area)`` picks absent (the first ``times`` lookups only)."""
    from build123d import Face

    real = mesh_input._face_triangulation
    calls = {"n": 0}

    def patched(face):
        if which(Face(face).area) and (times is None or calls["n"] < times):
            calls["n"] += 1
            return None, None
        return real(face)

    monkeypatch.setattr(mesh_input, "_face_triangulation", patched)
    return calls


def test_a_step_face_left_untriangulated_is_meshed_again(tmp_path, monkeypatch):
    path = _notched_box_step(tmp_path / "notched.step")
    reference, _ = load_part_file(path)
    calls = _untriangulated(monkeypatch, lambda area: area > 99, times=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mesh, units = load_part_file(path)
    assert calls["n"] == 1 and mesh.to_trimesh().is_watertight and mesh.notes == []
    assert np.isclose(mesh.to_trimesh().volume, reference.to_trimesh().volume)


def test_a_small_step_face_never_triangulated_is_left_out_with_a_warning_and_a_note(tmp_path, monkeypatch):
    from varoffset_core import OffsetParams, compute_offset

    path = _notched_box_step(tmp_path / "notched.step")
    _untriangulated(monkeypatch, lambda area: area < 1e-3)
    with pytest.warns(mesh_input.UntriangulatedFaceWarning, match="3 face"):
        result = compute_offset(path, OffsetParams(resolution=24, radius_map="constant:3", medial_axis=False))
    notes = result.report["input"]["notes"]
    assert len(notes) == 1 and notes[0].startswith("3 face(s) of the STEP file") and result.mesh.is_watertight


def test_a_step_face_whose_loss_opens_the_solid_is_an_input_error(tmp_path, monkeypatch):
    path = _notched_box_step(tmp_path / "notched.step")
    _untriangulated(monkeypatch, lambda area: area > 99)
    with pytest.raises(InputError, match=r"could not triangulate 6 face\(s\) of solid 1 of 1.*not closed — repair"):
        load_part_file(path)


def test_coordinates_are_rounded_to_float32_so_every_face_gives_the_same_offset():
    """A text STL read as float64 (trimesh) and as float32 (MeshLab's reader) is the same part to the core."""
    from varoffset_core import OffsetParams, compute_offset
    from varoffset_core.mesh_input import FLOAT32_MOVE_LIMIT, float32_coordinates

    box = trimesh.creation.box((10, 10, 10))
    near = box.vertices + [0.1, 0.2, 1.0 / 3.0]  # none of them float32 numbers
    rounded = float32_coordinates(near)
    assert np.array_equal(rounded, near.astype(np.float32).astype(np.float64)) and not np.array_equal(rounded, near)
    far = box.vertices + 1e8  # float32 would move corners by mm: kept as given
    assert np.array_equal(float32_coordinates(far), far)
    assert np.abs(float32_coordinates(near) - near).max() <= FLOAT32_MOVE_LIMIT * 10.0

    params = OffsetParams(resolution=32, radius_map="constant:3")
    as_float64 = compute_offset((near, box.faces), params).mesh
    as_float32 = compute_offset((near.astype(np.float32).astype(np.float64), box.faces), params).mesh
    assert np.array_equal(as_float64.vertices, as_float32.vertices)
    assert np.array_equal(as_float64.faces, as_float32.faces)
