"""Parity of today's core with the dense pipeline (issue 17): the same offsets where both run?

    nice -n 10 .venv/bin/python benchmarks/dense_parity.py --dense-tree /work/dense_ref [--new-tree .]
        [--resolutions 128 256] [--only NAME ...] [--workdir /tmp/dense_parity] [--json OUT.json] [--reuse]

The dense pipeline is commit ``3be23ed^`` (the parent of the first memory commit of #17), checked out
as a worktree: ``git worktree add /work/dense_ref 3be23ed^``. Each tree's ``varoffset_core`` runs as
``python -m varoffset_core`` in a cold process with ``PYTHONPATH`` set to that tree, from a neutral
working folder (so the current folder cannot shadow it; the first run of each tree prints the
``varoffset_core.__file__`` it imported, and the script refuses a tree that imports another's), and
``NUMBA_CACHE_DIR`` a folder of its own per tree. One untimed warm-up run per tree fills the numba
cache first.

Inputs: every mesh in ``../shared/meshes`` (STL, OFF, STEP; the two parts in metres and inches get
``--scale`` 1000 and 25.4, as ``tests/test_real_meshes.py`` does) and the build123d fixtures of
``tests/fixtures.py``, written to binary STL in the work folder. Per input and N, two runs per tree:
``--no-postprocess --fields F.npz`` (the raw marching-cubes mesh and the grids, of which the
``medial_axis`` mask is the slit) and the defaults (the final mesh). The runs go one at a time, the
two trees alternating.

Figures per input and N:

- ``raw_hausdorff_vox`` / ``final_hausdorff_vox``: the symmetric Hausdorff distance of the two trees'
  meshes in voxels of the grid: pymeshlab's ``get_hausdorff_distance`` both ways, each sampling every
  vertex plus ``max(200000, 2 * faces)`` points on the faces of the sampled mesh and finding the
  closest point on the other surface (exact point-to-triangle distances), the larger maximum of the two;
- ``raw_volume_pct`` / ``final_volume_pct``: 100 (V_new / V_dense - 1), trimesh's volume;
- slit: voxels of each mask, voxels set in both, voxels that differ, and the fraction of each mask's
  voxels within one voxel of the other's (the other mask dilated by a 3x3x3 cube), the smaller of the
  two;
- the wall time of each run from outside, and its peak memory as its report gives it (``peak_memory_mb``;
  the child's ``ru_maxrss`` is no measure here: Linux carries the forking parent's resident size into the
  child's, and this script holds the meshes it compared).

Bounds (issue 17): raw within 0.25 voxel; final within 0.25 voxel + 2 max_error / voxel
(``output.max_error`` of the report, the larger of the two runs'); volume within 0.1 % (raw and final);
slit identical or >= 99 % within one voxel. A run the command refuses is recorded with its last
error line and the input skipped.

``--float32-controls``: after an input fails, both cores run once more on a binary STL of the part as
the new core reads it (scaled and rounded to float32 by ``mesh_input.float32_coordinates``, #16, which
the dense commit predates), when that rounding moves any coordinate: both then start from the same
corners, which tells #16's rounding from #17's slimmer stages. ``--new-tree`` should be a clean
checkout (a worktree of the commit under test): the report gives each tree's commit and any core file
changed in it.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import subprocess
import sys
import time

BENCH_DIR = pathlib.Path(__file__).resolve().parent
REPO_ROOT = BENCH_DIR.parent
SHARED_MESHES = pathlib.Path(os.environ.get("VAROFFSET_MESHES", REPO_ROOT.parent / "shared" / "meshes"))
MESH_SUFFIXES = (".stl", ".off", ".step", ".stp", ".obj", ".ply")
SCALES = {"trimesh_ADIS16480.stl": 1000.0, "trimesh_featuretype.stl": 25.4}
"""Parts not in millimetres (SOURCES.md): metres and inches."""
FIXTURES = ("u_shape", "rib_section", "stepped_plate", "box_with_bore_and_corner")
RAW_BOUND_VOX = 0.25
VOLUME_BOUND_PCT = 0.1
SLIT_WITHIN_ONE = 0.99
TIMEOUT_S = 1800.0


def shared_inputs(meshes_dir: pathlib.Path) -> list[tuple[str, pathlib.Path, float]]:
    """(name, path, scale) of every mesh file in the shared folder, smallest file first."""
    files = [p for p in meshes_dir.iterdir() if p.suffix.lower() in MESH_SUFFIXES]
    files.sort(key=lambda p: p.stat().st_size)
    return [(p.name, p, SCALES.get(p.name, 1.0)) for p in files]


def fixture_inputs(workdir: pathlib.Path, new_tree: pathlib.Path) -> list[tuple[str, pathlib.Path, float]]:
    """The build123d fixtures written to binary STL (in a child process with the new tree's tests)."""
    folder = workdir / "fixtures"
    folder.mkdir(parents=True, exist_ok=True)
    missing = [n for n in FIXTURES if not (folder / f"{n}.stl").exists()]
    if missing:
        code = ("import sys; sys.path.insert(0, sys.argv[1]); from tests import fixtures\n"
                "for name in sys.argv[3:]:\n"
                "    mesh, _ = getattr(fixtures, name)()\n"
                "    mesh.export(f'{sys.argv[2]}/{name}.stl', file_type='stl')\n")
        subprocess.run([sys.executable, "-c", code, str(new_tree), str(folder)] + missing, check=True, cwd=workdir)
    return [(f"fixture:{n}", folder / f"{n}.stl", 1.0) for n in FIXTURES]


def run_core(tree: pathlib.Path, args: list[str], cwd: pathlib.Path, cache: pathlib.Path) -> dict:
    """One cold ``python -m varoffset_core`` of ``tree``: return code, wall time, last stderr line."""
    env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_CACHE_DIR=str(cache))
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "varoffset_core"] + args, cwd=cwd, env=env,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, errors="replace")
    wall = time.perf_counter() - start
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    return {"returncode": proc.returncode, "wall_s": round(wall, 2), "last_stderr": lines[-1] if lines else ""}


def imported_file(tree: pathlib.Path, cwd: pathlib.Path) -> str:
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, "-c", "import varoffset_core; print(varoffset_core.__file__)"],
                         cwd=cwd, env=env, capture_output=True, text=True, check=True)
    return out.stdout.strip()


def symmetric_hausdorff(a, b) -> float:
    """Largest distance between two trimesh surfaces (file units), vertices and face samples, both ways."""
    import numpy as np
    import pymeshlab

    ms = pymeshlab.MeshSet()
    for mesh in (a, b):
        ms.add_mesh(pymeshlab.Mesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int32)))
    scale = float(np.linalg.norm(a.extents))
    found = []
    for s, t, mesh in ((0, 1, a), (1, 0, b)):
        found.append(ms.get_hausdorff_distance(sampledmesh=s, targetmesh=t, samplevert=True, sampleface=True,
                                               sampleedge=False, samplenum=max(200_000, 2 * len(mesh.faces)),
                                               maxdist=pymeshlab.PureValue(scale))["max"])
    return float(max(found))


def slit_figures(dense_npz: pathlib.Path, new_npz: pathlib.Path) -> dict:
    import numpy as np
    from scipy import ndimage

    with np.load(dense_npz) as d, np.load(new_npz) as n:
        a = d["medial_axis"].astype(bool)
        b = n["medial_axis"].astype(bool)
        same_grid = (a.shape == b.shape and np.allclose(d["origin"], n["origin"], rtol=0, atol=1e-9)
                     and abs(float(d["voxel_size"]) - float(n["voxel_size"])) < 1e-12)
    out = {"same_grid": bool(same_grid), "dense_voxels": int(a.sum()), "new_voxels": int(b.sum())}
    if a.shape != b.shape:
        out.update(identical=False, within_one=0.0)
        return out
    cube = np.ones((3, 3, 3), bool)
    both = int(np.count_nonzero(a & b))
    differ = int(np.count_nonzero(a ^ b))
    a_near_b = float(np.count_nonzero(a & ndimage.binary_dilation(b, cube)) / a.sum()) if a.any() else 1.0
    b_near_a = float(np.count_nonzero(b & ndimage.binary_dilation(a, cube)) / b.sum()) if b.any() else 1.0
    out.update(both=both, differ=differ, identical=differ == 0, within_one=min(a_near_b, b_near_a))
    return out


def compare(entry: dict, files: dict) -> dict:
    """The figures and verdicts of one input and N from the four runs' files."""
    import trimesh

    reports = {k: json.loads(pathlib.Path(v["report"]).read_text()) for k, v in files.items()}
    voxel = reports[("dense", "raw")]["grid"]["voxel_size"]
    voxel_new = reports[("new", "raw")]["grid"]["voxel_size"]
    out = {"voxel_mm": voxel, "voxel_same": abs(voxel - voxel_new) <= 1e-12 * voxel,
           "grid_shape": reports[("new", "raw")]["grid"]["shape"]}
    for mode in ("raw", "final"):
        dense = trimesh.load(files[("dense", mode)]["mesh"], process=False)
        new = trimesh.load(files[("new", mode)]["mesh"], process=False)
        h = symmetric_hausdorff(dense, new) / voxel
        vol = 100.0 * (float(new.volume) / float(dense.volume) - 1.0)
        out[f"{mode}_hausdorff_vox"] = h
        out[f"{mode}_volume_pct"] = vol
        out[f"{mode}_triangles"] = [len(dense.faces), len(new.faces)]
        out[f"{mode}_identical_files"] = (pathlib.Path(files[("dense", mode)]["mesh"]).read_bytes()
                                          == pathlib.Path(files[("new", mode)]["mesh"]).read_bytes())
    max_error = max(reports[("dense", "final")]["output"]["max_error"], reports[("new", "final")]["output"]["max_error"])
    out["max_error_mm"] = max_error
    out["final_bound_vox"] = RAW_BOUND_VOX + 2.0 * max_error / voxel
    out["slit"] = slit_figures(pathlib.Path(files[("dense", "raw")]["fields"]),
                               pathlib.Path(files[("new", "raw")]["fields"]))
    out["pass"] = {
        "raw_hausdorff": out["raw_hausdorff_vox"] <= RAW_BOUND_VOX,
        "final_hausdorff": out["final_hausdorff_vox"] <= out["final_bound_vox"],
        "raw_volume": abs(out["raw_volume_pct"]) <= VOLUME_BOUND_PCT,
        "final_volume": abs(out["final_volume_pct"]) <= VOLUME_BOUND_PCT,
        "slit": bool(out["slit"]["identical"] or out["slit"]["within_one"] >= SLIT_WITHIN_ONE),
    }
    out["all_pass"] = all(out["pass"].values())
    return out


def run_input(name: str, path: pathlib.Path, scale: float, n: int, trees: dict, workdir: pathlib.Path,
              reuse: bool) -> dict:
    """The four runs of one input at one N (dense and new alternating), then the comparison."""
    stem = name.replace(":", "_").replace(".", "_")
    entry = {"input": name, "path": str(path), "resolution": n, "scale": scale, "runs": {}}
    files = {}
    for mode in ("raw", "final"):
        for tree in ("dense", "new"):
            base = workdir / "runs" / f"{stem}_{n}_{mode}_{tree}"
            mesh, report, fields = f"{base}.ply", f"{base}.json", f"{base}.npz"
            args = [str(path), "-o", mesh, "--resolution", str(n), "--report", report, "--quiet"]
            if scale != 1.0:
                args += ["--scale", repr(scale)]
            if mode == "raw":
                args += ["--no-postprocess", "--fields", fields]
            done = reuse and os.path.exists(mesh) and os.path.exists(report) and (mode == "final" or os.path.exists(fields))
            if done and os.path.exists(f"{base}.run.json"):
                run = json.loads(pathlib.Path(f"{base}.run.json").read_text())
            else:
                run = run_core(trees[tree]["path"], args, workdir, trees[tree]["cache"])
                pathlib.Path(f"{base}.run.json").write_text(json.dumps(run))
            entry["runs"][f"{tree}_{mode}"] = run
            print(f"  {name} N={n} {mode:5s} {tree:5s}: rc {run['returncode']}, {run['wall_s']:.1f} s "
                  f"{'' if run['returncode'] == 0 else run['last_stderr']}", flush=True)
            if run["returncode"] != 0:
                entry["skipped"] = f"{tree} {mode} exited {run['returncode']}: {run['last_stderr']}"
                return entry
            files[(tree, mode)] = {"mesh": mesh, "report": report, "fields": fields}
    entry.update(compare(entry, files))
    return entry


def float32_copy(name: str, path: pathlib.Path, scale: float, new_tree: pathlib.Path,
                 workdir: pathlib.Path) -> pathlib.Path | None:
    """A binary STL of the part as the new core reads it (scaled, rounded to float32 by its
    ``float32_coordinates``, #16), or None when that rounding leaves the part as the dense core reads it.

    The dense core (before #16) keeps float64 coordinates; fed this file at scale 1 both cores start
    from the same corners, which tells #16's rounding from #17's work.
    """
    out = workdir / "float32" / (name.replace(":", "_").replace(".", "_") + ".stl")
    out.parent.mkdir(exist_ok=True)
    code = ("import sys, numpy as np, trimesh\n"
            "from varoffset_core.mesh_input import load_part_file, float32_coordinates\n"
            "mesh, _ = load_part_file(sys.argv[1])\n"
            "v = np.asarray(mesh.vertices, np.float64) * float(sys.argv[2])\n"
            "r = float32_coordinates(v)\n"
            "print(int(np.count_nonzero(r != v)))\n"
            "trimesh.Trimesh(r, np.asarray(mesh.faces), process=False).export(sys.argv[3], file_type='stl')\n")
    found = subprocess.run([sys.executable, "-c", code, str(path), repr(scale), str(out)], cwd=workdir,
                           env=dict(os.environ, PYTHONPATH=str(new_tree)), capture_output=True, text=True)
    if found.returncode != 0:
        print(f"  float32 copy of {name} failed: {found.stderr.strip().splitlines()[-1:]}", flush=True)
        return None
    moved = int(found.stdout.strip().splitlines()[-1])
    print(f"  {name}: float32 rounding changes {moved} coordinates", flush=True)
    return out if moved else None


def summary_line(e: dict) -> str:
    if "skipped" in e:
        return f"{e['input']:40s} N={e['resolution']}: skipped ({e['skipped']})"
    s = e["slit"]
    return (f"{e['input']:40s} N={e['resolution']}: raw {e['raw_hausdorff_vox']:.3f} vox {e['raw_volume_pct']:+.4f}%  "
            f"final {e['final_hausdorff_vox']:.3f}/{e['final_bound_vox']:.3f} vox {e['final_volume_pct']:+.4f}%  "
            f"slit {s['dense_voxels']}/{s['new_voxels']} differ {s.get('differ')} within1 {s['within_one']:.4f}  "
            f"{'PASS' if e['all_pass'] else 'FAIL ' + ','.join(k for k, v in e['pass'].items() if not v)}")


def report_peak(workdir: pathlib.Path, entry: dict, mode: str, tree: str) -> float:
    """The run's own peak memory: its report's ``peak_memory_mb`` (MiB)."""
    stem = entry["input"].replace(":", "_").replace(".", "_")
    path = workdir / "runs" / f"{stem}_{entry['resolution']}_{mode}_{tree}.json"
    return json.loads(path.read_text()).get("peak_memory_mb") or float("nan")


def markdown_table(results: dict, workdir: pathlib.Path) -> str:
    """The docs table: one row per input and N."""
    head = ("| input | N | voxel (mm) | raw: Hausdorff (voxel), ΔV | final: Hausdorff / bound (voxel), ΔV "
            "| slit voxels dense / new, differing, within 1 voxel | wall s dense / new (raw + final) "
            "| peak MiB dense / new | verdict |")
    rows = [head, "|" + "---|" * 9]
    for e in sorted(results["entries"], key=lambda e: (e["resolution"], e["input"].startswith("fixture"),
                                                       e["input"])):
        name = e["input"]
        if "skipped" in e:
            rows.append(f"| {name} | {e['resolution']} | | | | | | | skipped: {e['skipped']} |")
            continue
        r, s = e["runs"], e["slit"]
        wall = [r[f"{t}_raw"]["wall_s"] + r[f"{t}_final"]["wall_s"] for t in ("dense", "new")]
        peak = [max(report_peak(workdir, e, m, t) for m in ("raw", "final")) for t in ("dense", "new")]
        failed = [k for k, v in e["pass"].items() if not v]
        verdict = "pass" if not failed else "FAIL: " + ", ".join(failed)
        raw_same = " (same file)" if e.get("raw_identical_files") else ""
        final_same = " (same file)" if e.get("final_identical_files") else ""
        rows.append(f"| {name} | {e['resolution']} | {e['voxel_mm']:.4g} | {e['raw_hausdorff_vox']:.3f}, "
                    f"{e['raw_volume_pct']:+.4f} %{raw_same} | {e['final_hausdorff_vox']:.3f} / "
                    f"{e['final_bound_vox']:.3f}, {e['final_volume_pct']:+.4f} %{final_same} | {s['dense_voxels']} / "
                    f"{s['new_voxels']}, {s.get('differ')}, {100 * s['within_one']:.2f} % | {wall[0]:.1f} / "
                    f"{wall[1]:.1f} | {peak[0]:.0f} / {peak[1]:.0f} | {verdict} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dense-tree", required=True, type=pathlib.Path, help="worktree of 3be23ed^")
    parser.add_argument("--new-tree", default=REPO_ROOT, type=pathlib.Path)
    parser.add_argument("--resolutions", type=int, nargs="+", default=[128, 256])
    parser.add_argument("--only", nargs="+", default=None, help="input names (mesh file names or fixture:NAME)")
    parser.add_argument("--workdir", type=pathlib.Path, default=pathlib.Path("/tmp/dense_parity"))
    parser.add_argument("--json", type=pathlib.Path, default=None, help="write the results here (after every input)")
    parser.add_argument("--reuse", action="store_true", help="reuse the runs already in the work folder")
    parser.add_argument("--no-fixtures", action="store_true")
    parser.add_argument("--float32-controls", action="store_true",
                        help="after an input fails, run both cores on a float32 binary STL of it (scaled): "
                             "tells the new core's float32 rounding (#16) from #17")
    parser.add_argument("--table", action="store_true", help="print the markdown table of --json and stop")
    args = parser.parse_args(argv)
    if args.table:
        print(markdown_table(json.loads(args.json.read_text()), args.workdir.resolve()))
        return 0
    workdir = args.workdir.resolve()
    (workdir / "runs").mkdir(parents=True, exist_ok=True)
    trees = {}
    for key, tree in (("dense", args.dense_tree.resolve()), ("new", args.new_tree.resolve())):
        found = imported_file(tree, workdir)
        print(f"{key}: varoffset_core from {found}", flush=True)
        if not found.startswith(str(tree) + os.sep):
            print(f"{key} tree {tree} imports {found}", file=sys.stderr)
            return 2
        cache = workdir / f"numba_{key}"
        cache.mkdir(exist_ok=True)
        head = subprocess.run(["git", "-C", str(tree), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(tree), "status", "--porcelain", "--", "varoffset_core"],
                               capture_output=True, text=True).stdout.split()[1::2]
        print(f"{key}: {tree} at {head}, changed core files: {dirty or 'none'}", flush=True)
        trees[key] = {"path": tree, "cache": cache, "imports": found, "head": head, "dirty": dirty}
    for key, tree in trees.items():
        for extra in (["--no-postprocess"], []):
            warm = run_core(tree["path"], [str(SHARED_MESHES / "trimesh_shared.stl"), "-o",
                                           str(workdir / f"warm_{key}.ply"), "--resolution", "128", "--quiet"] + extra,
                            workdir, tree["cache"])
            print(f"warm-up {key} {' '.join(extra)}: rc {warm['returncode']}, {warm['wall_s']:.1f} s", flush=True)
    inputs = shared_inputs(SHARED_MESHES) + ([] if args.no_fixtures else fixture_inputs(workdir, args.new_tree.resolve()))
    if args.only:
        inputs = [i for i in inputs if i[0] in args.only]
    results = {"date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
               "command": " ".join(sys.argv), "trees": {k: {"path": str(v["path"]), "head": v["head"], "changed_core_files": v["dirty"]}
                         for k, v in trees.items()},
               "entries": []}
    if args.json and args.json.exists() and args.reuse:
        old = json.loads(args.json.read_text())
        results["entries"] = [e for e in old.get("entries", [])]
    for n in args.resolutions:
        for name, path, scale in inputs:
            entry = run_input(name, path, scale, n, trees, workdir, args.reuse)
            results["entries"] = [e for e in results["entries"]
                                  if not (e["input"] == name and e["resolution"] == n)] + [entry]
            print(summary_line(entry), flush=True)
            if args.float32_controls and not entry.get("all_pass", True):
                copy = float32_copy(name, path, scale, trees["new"]["path"], workdir)
                if copy is not None:
                    control = run_input(f"{name} [float32 copy]", copy, 1.0, n, trees, workdir, args.reuse)
                    control["control_of"] = name
                    results["entries"] = [e for e in results["entries"] if not (
                        e["input"] == control["input"] and e["resolution"] == n)] + [control]
                    print(summary_line(control), flush=True)
            if args.json:
                args.json.write_text(json.dumps(results, indent=1))
    print()
    for e in results["entries"]:
        print(summary_line(e))
    return 0


if __name__ == "__main__":
    sys.exit(main())
