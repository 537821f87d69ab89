"""What a designer takes away (issue 18): ``varoffset-thermal --export-boundary`` writes the design boundary with
each element's patch, optimal temperature and mean heat flux (.vtp or .ply) and a CSV per patch.

The files are read back — the VTK XML PolyData by a parse that checks the format's structure (the elements and
attributes of the VTK XML file format, https://docs.vtk.org/en/latest/vtk_file_formats/vtkxml_file_format.html,
and the counts and offsets they imply), and by VTK's own reader when the ``vtk`` wheel is installed — and the
fluxes are checked against the report's totals and against the energy the part and the steel lose over the cycle
(implicit Euler conserves it exactly).
"""

from __future__ import annotations

import csv
import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import trimesh

from varoffset_core import OffsetParams, compute_offset
from varoffset_core.atomic_outputs import OutputSet
from varoffset_core.thermal import ThermalParams, evaluate
from varoffset_core.thermal.boundary_export import SECTION_DEPTH_MM, boundary_elements, export_boundary
from varoffset_core.thermal.cli import main as thermal_main

from .fixtures import rib_section

VTK_TYPES = {"Int32": int, "Int64": int, "Float32": float, "Float64": float, "UInt8": int}


def read_vtp(path):
    """Parse an ASCII VTK XML PolyData file, checking its structure; return points, cells, cell and field data."""
    root = ET.parse(path).getroot()
    assert root.tag == "VTKFile" and root.get("type") == "PolyData" and root.get("version")
    assert root.get("byte_order") in ("LittleEndian", "BigEndian")
    assert [c.tag for c in root] == ["PolyData"]
    poly = root.find("PolyData")
    pieces = poly.findall("Piece")
    assert len(pieces) == 1
    piece = pieces[0]
    counts = {k: int(piece.get(k)) for k in ("NumberOfPoints", "NumberOfVerts", "NumberOfLines", "NumberOfStrips",
                                             "NumberOfPolys")}
    assert set(c.tag for c in piece) <= {"PointData", "CellData", "Points", "Verts", "Lines", "Strips", "Polys"}

    def array(el, tuples=None):
        assert el.tag == "DataArray" and el.get("format") == "ascii" and el.get("type") in VTK_TYPES
        comps = int(el.get("NumberOfComponents", "1"))
        values = np.array([VTK_TYPES[el.get("type")](v) for v in el.text.split()])
        if tuples is not None:
            assert values.size == tuples * comps, (el.get("Name"), values.size, tuples, comps)
        return values.reshape(-1, comps) if comps > 1 else values

    pts = piece.find("Points").findall("DataArray")
    assert len(pts) == 1 and pts[0].get("NumberOfComponents") == "3"
    points = array(pts[0], counts["NumberOfPoints"])
    kinds = [k for k in ("Verts", "Lines", "Strips", "Polys") if counts["NumberOf" + k] > 0]
    assert len(kinds) == 1
    kind = kinds[0]
    topo = {a.get("Name"): a for a in piece.find(kind).findall("DataArray")}
    assert set(topo) == {"connectivity", "offsets"}
    conn = array(topo["connectivity"])
    offsets = array(topo["offsets"], counts["NumberOf" + kind])
    assert np.all(np.diff(np.concatenate([[0], offsets])) > 0) and offsets[-1] == conn.size
    assert conn.min() >= 0 and conn.max() < counts["NumberOfPoints"]
    n_cells = counts["NumberOf" + kind]
    cell_data = {a.get("Name"): array(a, n_cells) for a in piece.find("CellData").findall("DataArray")}
    scalars = piece.find("CellData").get("Scalars")
    assert scalars is None or scalars in cell_data
    field = {a.get("Name"): array(a, int(a.get("NumberOfTuples")))[0]
             for a in poly.find("FieldData").findall("DataArray")}
    cells = np.split(conn, offsets[:-1])
    return {"kind": kind, "points": points, "cells": cells, "cell_data": cell_data, "field": field}


def read_ply(path):
    """Parse the ASCII PLY of ``write_ply``: vertices, and faces or edges with their properties."""
    with open(path) as fh:
        lines = fh.read().splitlines()
    assert lines[0] == "ply" and lines[1] == "format ascii 1.0"
    end = lines.index("end_header")
    elements, current = [], None
    for line in lines[2:end]:
        words = line.split()
        if words[0] == "element":
            current = {"name": words[1], "count": int(words[2]), "props": []}
            elements.append(current)
        elif words[0] == "property":
            current["props"].append(words[-1])
    assert [e["name"] for e in elements][0] == "vertex"
    body = lines[end + 1:]
    vertex, other = elements
    points = np.array([[float(v) for v in line.split()] for line in body[:vertex["count"]]])
    rows = [line.split() for line in body[vertex["count"]:vertex["count"] + other["count"]]]
    assert len(body) == vertex["count"] + other["count"]
    if other["name"] == "face":
        cells = [np.array(r[1:1 + int(r[0])], dtype=int) for r in rows]
        rest = [r[1 + int(r[0]):] for r in rows]
        names = other["props"][1:]
    else:
        assert other["name"] == "edge"
        cells = [np.array(r[:2], dtype=int) for r in rows]
        rest = [r[2:] for r in rows]
        names = other["props"][2:]
    data = {name: np.array([float(r[i]) for r in rest]) for i, name in enumerate(names)}
    return {"kind": other["name"], "points": points, "cells": cells, "cell_data": data}


def read_csv(path):
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def released_heat_J(result, depth_mm=None):
    """Heat part and steel lose over (0, t_c]: Σ ρ c V (T⁰ − T(t_c)), J (per ``depth_mm`` on a section)."""
    system = result.problem.system
    joules = float(np.sum(system.capacity * system.dt * (result.problem.T0 - result.state_tc)))
    return joules if depth_mm is None else joules * depth_mm / result.grid.h


@pytest.fixture(scope="module")
def rib_files(tmp_path_factory):
    part, _ = rib_section()
    result = compute_offset(part, OffsetParams(voxel_size=1.0, radius_map="constant:5", medial_axis=True,
                                               inner_offset=0.5))
    d = tmp_path_factory.mktemp("export")
    part.export(d / "part.stl")
    result.mesh.export(d / "offset.stl")
    result.inner_mesh.export(d / "inner.stl")
    np.savez(d / "fields.npz", **{k: np.asarray(v) for k, v in result.fields.items()})
    return d


def test_vtp_on_a_section_carries_the_fluxes_of_the_report(rib_files, tmp_path):
    d = rib_files
    vtp, report = tmp_path / "boundary.vtp", tmp_path / "thermal.json"
    assert thermal_main([str(d / "part.stl"), str(d / "offset.stl"), "--fields", str(d / "fields.npz"), "--section",
                         "y=0", "--voxel-size", "1", "--patch-size", "20", "--iterations", "2", "--steps", "40",
                         "--inner", str(d / "inner.stl"), "--report", str(report), "--export-boundary", str(vtp),
                         "--plot", str(tmp_path / "th"), "--quiet"]) == 0
    r = json.loads(report.read_text())
    v = read_vtp(vtp)
    # segments in the section plane, one per design face of the grid, the slit's walls included
    assert v["kind"] == "Lines" and all(c.size == 2 for c in v["cells"])
    assert len(v["cells"]) == r["grid"]["boundary_faces"] and r["grid"]["cut_faces"] > 0
    assert np.allclose(v["points"][:, 1], 0.0)
    lengths = np.array([np.linalg.norm(np.diff(v["points"][c], axis=0)) for c in v["cells"]])
    assert np.allclose(lengths, r["grid"]["voxel_size"])
    data = v["cell_data"]
    assert np.allclose(data["area_mm2"], lengths * SECTION_DEPTH_MM)
    # each element has its patch's optimal temperature
    u = np.array(r["patch_temperatures"])
    assert set(np.unique(data["patch_id"])) == set(range(r["patches"]))
    assert np.allclose(data["temperature_C"], u[data["patch_id"]], atol=1e-4)
    # Σ flux × area × t_c is the report's heat per cycle (both per mm of depth), to the file's 9 digits
    t_c = r["params"]["cooling_time"]
    joules = float(np.sum(data["mean_heat_flux_W_m2"] * data["area_mm2"] * 1e-6) * t_c)
    # (negative here: with the steel starting at 50 °C, the patches near 110 °C heat the mould over this cycle)
    assert abs(r["boundary_heat"]["heat_per_cycle_J"]) > 1.0
    assert joules == pytest.approx(r["boundary_heat"]["heat_per_cycle_J"], rel=1e-7)
    assert v["field"]["heat_per_cycle_J"] == pytest.approx(joules, rel=1e-7)
    assert r["outputs"]["boundary"]["elements"] == len(v["cells"])
    # the table beside it: one row per patch, the same temperatures, the heats adding up to the total
    table = read_csv(tmp_path / "boundary_patches.csv")
    assert np.array_equal(table["patch_id"], np.arange(r["patches"]))
    assert np.allclose(table["temperature_C"], u, atol=1e-4)
    assert table["heat_per_cycle_J"].sum() == pytest.approx(joules, rel=1e-6)
    assert np.allclose(table["heat_per_cycle_J"], table["mean_heat_W"] * t_c, rtol=1e-7)
    assert table["area_mm2"].sum() == pytest.approx(data["area_mm2"].sum(), rel=1e-7)
    assert (tmp_path / "th_boundary.png").stat().st_size > 1000


def test_vtp_reads_in_vtk(rib_files, tmp_path):
    vtk = pytest.importorskip("vtk")
    d = rib_files
    vtp = tmp_path / "b.vtp"
    assert thermal_main([str(d / "part.stl"), str(d / "offset.stl"), "--fields", str(d / "fields.npz"), "--section",
                         "y=0", "--voxel-size", "1", "--patch-size", "20", "--iterations", "0", "--steps", "20",
                         "--inner", str(d / "inner.stl"), "--export-boundary", str(vtp), "--quiet"]) == 0
    reader = vtk.vtkXMLPolyDataReader()
    reader.SetFileName(str(vtp))
    reader.Update()
    out = reader.GetOutput()
    mine = read_vtp(vtp)
    assert out.GetNumberOfLines() == len(mine["cells"]) > 0
    flux = out.GetCellData().GetArray("mean_heat_flux_W_m2")
    assert flux.GetNumberOfTuples() == len(mine["cells"])
    assert flux.GetRange() == pytest.approx((mine["cell_data"]["mean_heat_flux_W_m2"].min(),
                                             mine["cell_data"]["mean_heat_flux_W_m2"].max()))


@pytest.fixture(scope="module")
def box_result():
    """3D: a 10 × 10 × 4 mm polymer block in a 20 × 20 × 14 mm steel block, 1 mm cells, 8 mm patches."""
    part = trimesh.creation.box((10, 10, 4))
    offset = trimesh.creation.box((20, 20, 14))
    inner = trimesh.creation.box((9, 9, 3))
    return evaluate(part, offset, ThermalParams(voxel_size=1.0, patch_size=8.0, steps=20, max_iterations=1,
                                                lsq_start=False), inner=inner)


def test_boundary_heat_is_the_heat_the_mould_and_part_lose(box_result):
    el = boundary_elements(box_result)
    totals = el.totals()
    # the six faces of the steel block: 2 (20 × 20) + 4 (20 × 14) mm²
    assert totals["area_mm2"] == pytest.approx(2 * 400 + 4 * 280)
    assert totals["heat_per_cycle_J"] > 0
    assert totals["heat_per_cycle_J"] == pytest.approx(released_heat_J(box_result), rel=1e-9)


def test_ply_and_vtp_in_3d(box_result, tmp_path):
    with OutputSet() as files:
        info_ply = export_boundary(box_result, str(tmp_path / "b.ply"), files)
        info_vtp = export_boundary(box_result, str(tmp_path / "v.vtp"), files)
        files.commit()
    p, v = read_ply(tmp_path / "b.ply"), read_vtp(tmp_path / "v.vtp")
    assert p["kind"] == "face" and v["kind"] == "Polys"
    assert len(p["cells"]) == len(v["cells"]) == box_result.grid.boundary_cell.size == info_ply["elements"]
    assert np.allclose(p["points"], v["points"])
    t_c = box_result.problem.params.cooling_time
    for data in (p["cell_data"], v["cell_data"]):
        joules = float(np.sum(data["mean_heat_flux_W_m2"] * data["area_mm2"] * 1e-6)) * t_c
        assert joules == pytest.approx(info_vtp["heat_per_cycle_J"], rel=1e-7)
        assert joules == pytest.approx(released_heat_J(box_result), rel=1e-7)
    # squares of 1 mm², counter-clockwise seen from outside: their normals point away from the block's centre
    for cell in p["cells"]:
        q = p["points"][cell]
        n = np.cross(q[1] - q[0], q[2] - q[1])
        assert np.linalg.norm(n) == pytest.approx(1.0)
        assert np.dot(n, q.mean(axis=0)) > 0
    table = read_csv(tmp_path / "b_patches.csv")
    assert table["area_mm2"].sum() == pytest.approx(1920.0)
    assert table["heat_per_cycle_J"].sum() == pytest.approx(info_ply["heat_per_cycle_J"], rel=1e-6)


def test_export_boundary_bad_extension_is_refused_before_the_run(rib_files, tmp_path, capsys):
    d = rib_files
    with pytest.raises(SystemExit) as exc:
        thermal_main([str(d / "part.stl"), str(d / "offset.stl"), "--export-boundary", str(tmp_path / "b.vtk"),
                      "--quiet"])
    assert exc.value.code == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--export-boundary" in line and ".vtp" in line and " — " in line
    assert not list(tmp_path.iterdir())


def test_boundary_heat_with_latent_heat_is_the_enthalpy_drop():
    # with the polymer's latent heat (polypropylene, 95 J/g over 100-130 °C) the heat the boundary takes out over
    # the cycle is the drop of the enthalpy ρ (c T + L f(T)) of part and steel
    from varoffset_core.thermal.thermal_grid import POLYMER

    part, offset, inner = trimesh.creation.box((10, 10, 4)), trimesh.creation.box((20, 20, 14)), \
        trimesh.creation.box((9, 9, 3))
    params = ThermalParams(voxel_size=1.0, patch_size=8.0, steps=20, max_iterations=0, lsq_start=False,
                           latent_heat=True)
    r = evaluate(part, offset, params, inner=inner)
    grid = r.grid
    poly = grid.material_of_active() == POLYMER
    volume = (grid.h * 1e-3) ** 3
    T0, T1 = r.problem.T0, r.state_tc
    drop = volume * (np.sum(params.polymer.enthalpy(T0[poly]) - params.polymer.enthalpy(T1[poly]))
                     + np.sum(params.steel.enthalpy(T0[~poly]) - params.steel.enthalpy(T1[~poly])))
    latent = volume * params.polymer.rho * params.polymer.latent_heat * poly.sum()
    joules = boundary_elements(r).totals()["heat_per_cycle_J"]
    # a 4 mm block does not freeze through in 10 s; the latent heat released is most of it
    assert 0.3 * latent < drop - released_heat_J(r) < latent
    assert joules == pytest.approx(drop, rel=1e-6)


def test_cli_polymer_presets_latent_heat_and_mold_open_time(tmp_path, capsys):
    for name, (w, d, h) in (("part", (10, 10, 4)), ("offset", (20, 20, 14)), ("inner", (9, 9, 3))):
        trimesh.creation.box((w, d, h)).export(tmp_path / f"{name}.stl")
    files = [str(tmp_path / "part.stl"), str(tmp_path / "offset.stl"), "--inner", str(tmp_path / "inner.stl"),
             "--voxel-size", "1", "--patch-size", "8", "--steps", "20", "--iterations", "0", "--no-lsq-start",
             "--quiet"]
    report = tmp_path / "r.json"
    assert thermal_main(files + ["--latent-heat", "--solver", "direct", "--report", str(report)]) == 0
    r = json.loads(report.read_text())
    assert r["params"]["latent_heat"] is True and r["simulation"]["latent_heat"] is True
    assert r["materials"]["polymer"]["latent_heat"] == 95e3 and r["simulation"]["solver"] == "direct"
    assert thermal_main(files + ["--initial", "cyclic", "--mold-open-time", "3", "--report", str(report)]) == 0
    r = json.loads(report.read_text())
    assert r["params"]["mold_open_time"] == 3.0 and r["simulation"]["initial"]["mold_open_s"] == 3.0
    # --polymer keeps the preset's latent heat; the amorphous control has none, so --latent-heat is refused
    assert thermal_main(files + ["--polymer", "0.25", "900", "2000", "--latent-heat-value", "80",
                                 "--solidification-range", "105", "125", "--report", str(report)]) == 0
    polymer = json.loads(report.read_text())["materials"]["polymer"]
    assert (polymer["k"], polymer["latent_heat"], polymer["solidification_range"]) == (0.25, 80e3, [105, 125])
    assert thermal_main(files + ["--polymer-material", "abs", "--report", str(report)]) == 0
    assert json.loads(report.read_text())["materials"]["polymer"]["rho"] == 1050.0
    capsys.readouterr()
    for extra, flag in ((["--polymer-material", "abs", "--latent-heat"], "--latent-heat"),
                        (["--latent-heat", "--initial", "production"], "--latent-heat"),
                        (["--latent-heat-value", "-5"], "--latent-heat-value must be a number >= 0 J/g, got -5"),
                        (["--latent-heat-value", "nan"], "--latent-heat-value"),
                        (["--solidification-range", "130", "100"], "--solidification-range must be LOW HIGH")):
        with pytest.raises(SystemExit) as exc:
            thermal_main(files + extra)
        assert exc.value.code == 2
        line = capsys.readouterr().err.strip().splitlines()[-1]
        assert line.startswith("varoffset-thermal: error: ") and flag in line and " — " in line, line
