"""STL read and written without trimesh: the same arrays and bytes as trimesh's, and no trimesh on the STL path."""

from __future__ import annotations

import io
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
import trimesh

from varoffset_core import InputError
from varoffset_core.mesh_files import (LoadedMesh, StlFormatError, face_normals, nondegenerate_faces, read_stl,
                                       stl_bytes, write_mesh)
from varoffset_core.mesh_input import PartScaleWarning, load_part_file, prepare_part

from .conftest import real_mesh

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _trimesh_read(data: bytes):
    """trimesh's reading of STL bytes, as ``load_part_file`` used it: one mesh, the solids concatenated."""
    loaded = trimesh.load(io.BytesIO(data), file_type="stl", force=None, process=False)
    mesh = loaded.to_geometry() if isinstance(loaded, trimesh.Scene) else loaded
    return np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)


def _same_part(part, expected):
    """Every array of two prepared parts equal, dtypes included."""
    for name in ("vertices", "faces", "face_normals", "body_of_face"):
        a, b = getattr(part, name), getattr(expected, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert (part.watertight, part.boundary_edges, part.flipped_bodies) == \
        (expected.watertight, expected.boundary_edges, expected.flipped_bodies)


def _random_triangles(n=500, seed=3):
    rng = np.random.default_rng(seed)
    corners = rng.normal(size=(n, 3, 3)) * rng.uniform(1e-3, 1e3, size=(n, 1, 1))
    corners[::7, 2] = corners[::7, 0]                                  # two corners on one point
    corners[1::7, 2] = 0.5 * (corners[1::7, 0] + corners[1::7, 1])     # three corners on one line
    corners[2::7, 1] = corners[2::7, 0] + 1e-9                         # an edge shorter than 1e-8 mm
    return corners


def _ascii_solid(name: str, mesh) -> str:
    return trimesh.exchange.stl.export_stl_ascii(mesh).replace("solid \n", f"solid {name}\n", 1) \
        .replace("endsolid\n", f"endsolid {name}\n")


def test_binary_stl_reads_as_trimesh_reads_it():
    mesh = trimesh.creation.icosphere(3, radius=7.5)
    data = trimesh.exchange.stl.export_stl(mesh)
    vertices, faces = read_stl(data)
    expected = _trimesh_read(data)
    assert vertices.dtype == np.float64 and faces.dtype == np.int64
    assert np.array_equal(vertices, expected[0]) and np.array_equal(faces, expected[1])
    assert faces.shape == (len(mesh.faces), 3) and np.array_equal(faces.ravel(), np.arange(3 * len(mesh.faces)))


def test_ascii_stl_with_several_solids_reads_in_the_files_order():
    first, second = trimesh.creation.box((1, 2, 3)), trimesh.creation.icosphere(1, radius=0.3)
    second.apply_translation((5.123456789012345, -1.0 / 3.0, 2e-7))
    data = (_ascii_solid("Zeta", first) + _ascii_solid("alpha", second)).encode()
    vertices, faces = read_stl(data)
    assert len(faces) == len(first.faces) + len(second.faces)
    # the text's full float64 precision is kept (float32 rounding is prepare_part's, for every format alike)
    assert np.array_equal(vertices.reshape(-1, 3, 3), np.concatenate([first.triangles, second.triangles]))
    # trimesh merges the vertices of a file of several solids, which prepare_part does anyway
    _same_part(prepare_part(LoadedMesh(vertices, faces)), prepare_part(LoadedMesh(*_trimesh_read(data))))


@pytest.mark.parametrize("name", ["trimesh_multibody.stl", "fw13_mainboard_case_top_cover_main.stl",
                                  "shymel_rpi3b_case_base.stl", "trimesh_soup.stl"])
def test_shared_stl_files_read_as_trimesh_reads_them(name):
    data = real_mesh(name).read_bytes()
    vertices, faces = read_stl(data)
    expected = _trimesh_read(data)
    if name != "trimesh_multibody.stl":  # several solids: trimesh merges their vertices, prepare_part does too
        assert np.array_equal(vertices, expected[0]) and np.array_equal(faces, expected[1])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PartScaleWarning)  # the soup is under a millimetre across
        _same_part(prepare_part(LoadedMesh(vertices, faces)), prepare_part(LoadedMesh(*expected)))


def test_face_normals_are_trimeshs_to_the_bit():
    corners = _random_triangles()
    expected = trimesh.Trimesh(corners.reshape(-1, 3), np.arange(corners.shape[0] * 3).reshape(-1, 3),
                               process=False).face_normals
    normals = face_normals(corners)
    assert np.array_equal(normals, expected)
    assert np.all(normals[::7] == 0.0)
    lengths = np.linalg.norm(normals, axis=1)
    assert np.allclose(lengths[lengths > 0], 1.0, atol=1e-15)


def test_degenerate_faces_are_found_as_trimesh_finds_them():
    corners = _random_triangles()
    mesh = trimesh.Trimesh(corners.reshape(-1, 3), np.arange(corners.shape[0] * 3).reshape(-1, 3), process=False)
    for height in (1e-12, 1e-6, 0.1):
        keep = nondegenerate_faces(corners, height)
        assert np.array_equal(keep, mesh.nondegenerate_faces(height=height))
    keep = nondegenerate_faces(corners, 1e-12)
    assert not keep[::7].any() and not keep[1::7].any() and not keep[2::7].any() and keep[3::7].all()


def test_written_stl_is_trimeshs_export_byte_for_byte(tmp_path):
    mesh = trimesh.creation.annulus(2.0, 5.0, 3.0)
    mesh.apply_translation((100.25, -3.5, 7.0))
    assert stl_bytes(mesh.vertices, mesh.faces) == trimesh.exchange.stl.export_stl(mesh)
    path = tmp_path / "out.STL"
    write_mesh(path, mesh.vertices, mesh.faces)
    again = trimesh.load(path, process=False)
    assert np.array_equal(again.triangles.astype(np.float32), mesh.triangles.astype(np.float32))


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".off"])
def test_other_formats_are_written_through_trimesh(tmp_path, suffix):
    mesh = trimesh.creation.box((3, 4, 5))
    path = tmp_path / f"box{suffix}"
    write_mesh(path, mesh.vertices, mesh.faces)
    again = trimesh.load(path, process=True)
    assert again.is_watertight and np.isclose(again.volume, 60.0)


def test_a_truncated_binary_stl_says_so(tmp_path):
    data = trimesh.exchange.stl.export_stl(trimesh.creation.box((1, 1, 1)))
    path = tmp_path / "cut.stl"
    path.write_bytes(data[:-20])
    with pytest.raises(InputError, match=r"header gives 12 triangles \(684 bytes\) but the file has 664 bytes.*"
                                         r"truncated"):
        load_part_file(path)
    with pytest.raises(StlFormatError):
        read_stl(data + b"\0" * 7)


@pytest.mark.parametrize("text,match", [
    ("endsolid x\nsolid x\n", "comes before"),
    ("solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 zero\nvertex 0 1 0\nendloop\nendfacet\n"
     "endsolid x\n", "not a number"),
    ("solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nendloop\nendfacet\nendsolid x\n",
     "not whole triangles"),
])
def test_malformed_ascii_stl_is_an_input_error(tmp_path, text, match):
    path = tmp_path / "bad.stl"
    path.write_text(text)
    with pytest.raises(InputError, match=match) as raised:
        load_part_file(path)
    assert "check that the file is a valid mesh" in str(raised.value)


def test_an_stl_without_triangles_is_an_input_error(tmp_path):
    path = tmp_path / "empty_solid.stl"
    path.write_text("solid nothing\nendsolid nothing\n")
    with pytest.raises(InputError, match="holds no triangles"):
        load_part_file(path)
    header_only = tmp_path / "zero.stl"
    header_only.write_bytes(bytes(80) + np.uint32(0).tobytes())
    with pytest.raises(InputError, match="holds no triangles"):
        load_part_file(header_only)


def test_loaded_mesh_converts_to_trimesh():
    mesh = LoadedMesh(np.eye(3), np.array([[0, 1, 2]]), notes=["n"])
    converted = mesh.to_trimesh()
    assert isinstance(converted, trimesh.Trimesh) and np.array_equal(converted.vertices, np.eye(3))


def test_a_run_from_stl_to_stl_does_not_import_trimesh_or_scipys_graphs_and_hulls(tmp_path):
    """The command line's common case imports no mesh library (trimesh costs about half a second to import),
    nor scipy.sparse and scipy.spatial (as much again): the components, the hull and the rest are our own."""
    part = tmp_path / "plate.stl"
    part.write_bytes(trimesh.exchange.stl.export_stl(trimesh.creation.box((30, 20, 4))))
    output = tmp_path / "offset.stl"
    script = ("import sys\n"
              "for name in ('trimesh', 'scipy.sparse', 'scipy.spatial'):\n"
              "    sys.modules[name] = None  # importing it would raise\n"
              "from varoffset_core.cli import main\n"
              f"code = main([{str(part)!r}, '-o', {str(output)!r}, '--resolution', '24', '--radius-map', "
              "'constant:3', '--quiet'])\n"
              "assert code == 0, code\n"
              "print(sorted(m for m in sys.modules if m.split('.')[0] in ('networkx', 'scipy.optimize')))\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=REPO, timeout=600)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
    offset = trimesh.load(output, process=True)
    assert offset.is_watertight and np.allclose(np.ptp(offset.vertices, axis=0), (36, 26, 10), atol=0.6)
