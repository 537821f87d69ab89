"""The memory estimate against the measured peak: the calibration study of ``varoffset_core/memory.py``.

    python benchmarks/memory_estimate.py [--resolutions 128 256] [--meshes NAME ...] [--no-generated]
                                         [--u-shape] [--ribbed-box] [--json OUT.json]

For every shared mesh (``../shared/meshes``, or ``VAROFFSET_MESHES``) and resolution, and for a
generated input of over a million triangles at small grids, it

- runs ``python -m varoffset_core MESH -o OUT --resolution N --quiet`` in a cold process, one at a
  time, and measures its peak resident memory from outside (``measure.run_limited``: the summed
  ``VmHWM`` of the process tree, polled every 20 ms);
- computes the estimate the run checks (``memory.estimate_input`` and ``memory.estimate_run``
  for the part, grid and parameters the run builds, with the base of a fresh process);

and prints a table: mesh, N, input triangles, voxels, estimate, measured peak, their ratio and
the stage the estimate puts the peak in. The numba kernels must be cached first (run any offset
once): a first run compiles them and peaks about 0.35 GiB higher.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import tempfile
import warnings

BENCH_DIR = pathlib.Path(__file__).resolve().parent
REPO_ROOT = BENCH_DIR.parent
sys.path.insert(0, str(BENCH_DIR))
sys.path.insert(0, str(REPO_ROOT))

import measure  # noqa: E402

SHARED_MESHES = pathlib.Path(os.environ.get("VAROFFSET_MESHES", REPO_ROOT.parent / "shared" / "meshes"))
MESHES = (
    "shymel_rpi3b_case_base.stl", "awg_rpi_case_main_88k.stl", "balena_pizero_bot_case.stl",
    "fw13_mainboard_case_top_cover_main.stl", "fw13_mainboard_case_top_cover_202k.stl", "trimesh_box.stl",
    "trimesh_multibody.stl", "trimesh_shared.stl", "fw_expansion_card_shell_selftapping.stl",
    "libigl_fandisk.off", "trimesh_teapot.stl",
)
"""The shared meshes that give an offset with the default parameters (tests/test_real_meshes.py), and the teapot."""
GENERATED_SUBDIVISIONS = 8
"""``trimesh.creation.icosphere(8)``: 1,310,720 triangles, a 65 MB binary STL."""
GENERATED_RESOLUTIONS = (32, 64)
TIMEOUT_S = 1800.0
MEMORY_LIMIT_MB = 16_000.0


def estimate(path, resolution: int):
    """The run's memory estimate in a fresh process, bytes, and its peak stage."""
    from varoffset_core import memory
    from varoffset_core.grid import VoxelGrid
    from varoffset_core.mesh_input import load_part_file, prepare_part
    from varoffset_core.params import OffsetParams

    params = OffsetParams(resolution=resolution)
    radius_map = params.validate()
    reading = memory.estimate_input(path, base=memory.BASELINE_BYTES)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mesh, units = load_part_file(path)
        part = prepare_part(mesh, units=units, source=str(path))
    grid = VoxelGrid.around_bounds(part.bounds, radius_map.largest, resolution=resolution)
    # the measured command asks for no --fields, so its grids are freed after marching cubes
    return memory.estimate_run(part, grid, params, radius_map, base=reading.base, input_stage=reading.peak,
                               keep_grids=False)


def measure_run(path, resolution: int, workdir: pathlib.Path) -> measure.Measurement:
    """Peak of ``python -m varoffset_core`` on ``path`` in a cold process."""
    command = [sys.executable, "-m", "varoffset_core", str(path), "-o", str(workdir / "offset.stl"),
               "--resolution", str(resolution), "--quiet"]
    return measure.run_limited(command, timeout_s=TIMEOUT_S, memory_limit_mb=MEMORY_LIMIT_MB, cwd=str(REPO_ROOT))


def generated_input(workdir: pathlib.Path) -> pathlib.Path:
    """The generated input (an icosphere of over a million triangles, radius 20 mm) as a binary STL."""
    import trimesh

    path = workdir / f"icosphere{GENERATED_SUBDIVISIONS}.stl"
    trimesh.creation.icosphere(subdivisions=GENERATED_SUBDIVISIONS, radius=20.0).export(path)
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--resolutions", type=int, nargs="+", default=[128, 256])
    parser.add_argument("--meshes", nargs="+", default=list(MESHES), help="names in the shared meshes folder")
    parser.add_argument("--no-generated", action="store_true", help="leave out the generated input")
    parser.add_argument("--u-shape", action="store_true", help="also the benchmark's U-shape (benchmarks/inputs.py)")
    parser.add_argument("--ribbed-box", action="store_true", help="also the benchmark's ribbed box (benchmarks/inputs.py)")
    parser.add_argument("--estimate-only", action="store_true",
                        help="print the estimates without running (for grids too large to run here)")
    parser.add_argument("--json", type=pathlib.Path, help="also write the rows as JSON")
    args = parser.parse_args(argv)

    cases = []
    if SHARED_MESHES.is_dir():
        for n in args.resolutions:
            cases += [(SHARED_MESHES / name, name, n) for name in args.meshes if (SHARED_MESHES / name).exists()]
    else:
        print(f"{SHARED_MESHES} not found: the shared meshes are left out (set VAROFFSET_MESHES)", file=sys.stderr)
    rows = []
    header = (f"| {'mesh':42s} | {'N':>4s} | {'triangles':>9s} | {'voxels':>10s} | {'estimate MiB':>12s} "
              f"| {'measured MiB':>12s} | {'ratio':>5s} | {'peak stage':16s} |")
    print(header)
    print("|" + "|".join("-" * (len(c)) for c in header.split("|")[1:-1]) + "|", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        workdir = pathlib.Path(tmp)
        built = [name for name, asked in (("u_shape", args.u_shape), ("complex_box", args.ribbed_box)) if asked]
        if built:
            from inputs import prepare_parts

            for part in prepare_parts(built, workdir):
                cases += [(part.path, part.path.name, n) for n in args.resolutions]
        if not args.no_generated:
            generated = generated_input(workdir)
            cases += [(generated, generated.name, n) for n in GENERATED_RESOLUTIONS]
        for path, name, n in cases:
            est = estimate(path, n)
            if args.estimate_only:
                print(f"| {name:42s} | {n:4d} | {est.counts['triangles']:9d} | {est.counts['voxels']:10d} "
                      f"| {est.peak / 2 ** 20:12.0f} | {'':>12s} | {'':>5s} | {est.peak_stage:16s} |", flush=True)
                continue
            m = measure_run(path, n, workdir)
            ratio = est.peak / (m.peak_rss_mb * 2 ** 20) if m.peak_rss_mb else float("nan")
            row = dict(mesh=name, resolution=n, triangles=est.counts["triangles"], voxels=est.counts["voxels"],
                       samples=est.counts["samples"], faces=est.counts["faces"],
                       estimate_mb=round(est.peak / 2 ** 20, 1), measured_mb=round(m.peak_rss_mb, 1),
                       ratio=round(ratio, 3), peak_stage=est.peak_stage, status=m.status, wall_s=round(m.wall_s, 1),
                       stages_mb={k: round(v / 2 ** 20, 1) for k, v in est.stages.items()})
            rows.append(row)
            flag = "" if m.status == measure.OK else f" ({m.status}: {m.message})"
            print(f"| {name:42s} | {n:4d} | {row['triangles']:9d} | {row['voxels']:10d} | {row['estimate_mb']:12.0f} "
                  f"| {row['measured_mb']:12.0f} | {ratio:5.2f} | {est.peak_stage:16s} |{flag}", flush=True)
    ok = [r["ratio"] for r in rows if r["status"] == measure.OK]
    if ok:
        print(f"\nratio estimate / measured: {min(ok):.2f} to {max(ok):.2f} over {len(ok)} runs")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
