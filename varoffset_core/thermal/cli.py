"""``varoffset-thermal``: score an offset by the paper's quality function after inverse thermal optimisation."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

from ..command_line import CommandParser

PROG = "varoffset-thermal"
FLAGS = {"max_iterations": "--iterations", "max_time_factor": "max_time_factor"}
"""ThermalParams names whose flag is not ``--`` and the name with hyphens (or that have no flag)."""


def build_parser() -> argparse.ArgumentParser:
    p = CommandParser(
        prog=PROG,
        description="Inverse thermal optimisation on an offset solid: patch temperatures on the offset's outer "
                    "boundary (both slit walls included) minimise the quality function Q of the paper's "
                    "Equation (1). Lengths mm, temperatures °C, times s.")
    p.add_argument("part", metavar="PART", help="the part mesh (STL, OBJ, PLY, OFF, 3MF or STEP)")
    p.add_argument("offset", metavar="OFFSET", help="the offset solid from varoffset")
    p.add_argument("--fields", metavar="FIELDS.npz", help="the offset run's fields (varoffset --fields): the slit "
                   "is taken from its grid")
    p.add_argument("--section", metavar="AXIS=VALUE", help="a 2D run on a cross-section, e.g. y=0")
    p.add_argument("--voxel-size", type=float, metavar="MM", help="thermal cell size (default: the fields' voxel, "
                   "else 1/128 of the offset's extent)")
    p.add_argument("--cooling-time", type=float, default=10.0, metavar="S", help="t_c (default 10)")
    p.add_argument("--steps", type=int, default=200, metavar="N", help="time steps over t_c (default 200)")
    p.add_argument("--ejection-temp", type=float, default=90.0, metavar="C", help="T_ejec (default 90)")
    p.add_argument("--transition-temp", type=float, default=120.0, metavar="C", help="T_t (default 120)")
    p.add_argument("--melt-temp", type=float, default=230.0, metavar="C", help="initial part temperature (230)")
    p.add_argument("--mold-temp", type=float, default=50.0, metavar="C", help="initial steel temperature (50)")
    p.add_argument("--initial", default="uniform", metavar="KIND|FIELD.npz",
                   help="initial state: uniform (part at melt, steel at mold temperature; default), cyclic (the "
                        "periodic state of repeated shots, design boundary at the mold temperature), production "
                        "(the periodic state at the optimised patch temperatures themselves) or an NPZ with "
                        "temperature (3D array, °C), origin and voxel_size (mm)")
    p.add_argument("--bounds", type=float, nargs=2, default=(10.0, 110.0), metavar=("LOW", "HIGH"),
                   help="patch temperature bounds (default 10 110: the upper one below T_t)")
    p.add_argument("--patch-size", type=float, metavar="MM", help="size of the design patches on the offset's "
                   "surface: length on a section, square root of the area in 3D; their number follows (default 2 "
                   "on a section, 6 in 3D)")
    p.add_argument("--polymer-material", choices=["pp", "abs"], default="pp", help="polymer preset: pp "
                   "(polypropylene, semi-crystalline: k 0.2, rho 900, c 2000, latent heat 95 J/g over 100-130 °C) or "
                   "abs (amorphous control: k 0.19, rho 1050, c 1470, no latent heat); --polymer overrides k, rho, c")
    p.add_argument("--polymer", type=float, nargs=3, default=None, metavar=("K", "RHO", "C"),
                   help="the part's conductivity W/(m K), density kg/m³ and specific heat J/(kg K) (default the "
                        "preset's; the preset's latent heat data are kept)")
    p.add_argument("--latent-heat", action="store_true", help="release the polymer's latent heat over its "
                   "solidification range (an effective heat capacity c + L f'(T); nonlinear steps by Newton's "
                   "method, exact adjoint); not with --initial production; refused for an amorphous polymer (abs)")
    p.add_argument("--latent-heat-value", type=float, metavar="J_PER_G", help="the polymer's latent heat, J/g "
                   "(default the preset's: 95 for pp)")
    p.add_argument("--solidification-range", type=float, nargs=2, metavar=("LOW", "HIGH"), help="°C range over "
                   "which the latent heat is released on cooling (default the preset's: 100 130 for pp)")
    p.add_argument("--mold-open-time", type=float, default=5.0, metavar="S", help="mold-open phase of the cyclic "
                   "initial state, s (default 5): after each shot the part is out and the steel cools with the "
                   "cavity surface adiabatic; 0 for none (the production state has none)")
    p.add_argument("--solver", choices=["auto", "direct", "cg", "amg"], default="auto", help="linear solver: "
                   "direct (SuperLU factorisation), cg (conjugate gradients, diagonal preconditioner), amg "
                   "(conjugate gradients, algebraic-multigrid preconditioner, pyamg) or auto (direct on 2D grids "
                   "and 3D grids up to 50,000 cells, cg above)")
    p.add_argument("--steel", type=float, nargs=3, default=(25.0, 7800.0, 460.0), metavar=("K", "RHO", "C"),
                   help="the mold's conductivity, density and specific heat (default tool steel: 25 7800 460)")
    p.add_argument("--w-temperature", type=float, default=1.0, metavar="W", help="weight w_i of the temperature "
                   "term of Equation (1) (default 1)")
    p.add_argument("--w-morphology", type=float, default=1.0, metavar="W", help="weight w_j of the morphology "
                   "term (cooling rate and freeze time on A_tot,2; default 1)")
    p.add_argument("--inner-offset", type=float, default=0.5, metavar="MM", help="depth of A_tot,2, the core's "
                   "inner offset, capped at 0.4 of the local wall (default 0.5)")
    p.add_argument("--inner", metavar="MESH", help="A_tot,2 as a mesh: the offset run's inner offset (varoffset "
                   "--inner-offset D --inner-output MESH) instead of making it here")
    p.add_argument("--iterations", type=int, default=50, metavar="N", help="L-BFGS-B iterations (default 50)")
    p.add_argument("--no-lsq-start", action="store_true", help="start from the mold temperature, not from the "
                   "least-squares optimum of the temperature term")
    p.add_argument("--lsq-start", action="store_true", help="least-squares start also in 3D")
    p.add_argument("--max-cells", type=int, default=3_000_000, metavar="N", help="refuse larger grids")
    p.add_argument("--report", metavar="thermal.json", help="write the figures as JSON")
    p.add_argument("--plot", metavar="PREFIX", help="write PREFIX_history.png, PREFIX_section.png and "
                   "PREFIX_boundary.png (the design boundary's temperature and mean heat flux)")
    p.add_argument("--export-boundary", metavar="FILE", help="write the design boundary (slit walls included; "
                   "faces in 3D, segments on a section) with each element's patch id, optimal temperature and "
                   "mean heat flux over the cycle (W/m²) — FILE.vtp (VTK PolyData, ParaView) or FILE.ply — and "
                   "beside it FILE_patches.csv (per patch: area mm², temperature °C, mean heat W, heat per cycle J)")
    p.add_argument("--isosurface", type=float, metavar="FLUX", help="mean heat flux (W/m²) of the iso-surface")
    p.add_argument("--isosurface-output", metavar="PATH", help="where to write it (.stl, .ply, .obj, .off)")
    p.add_argument("--quiet", action="store_true")
    return p


def main(argv=None) -> int:
    """Entry point of ``varoffset-thermal``."""
    from ..command_line import OUTPUT_SUFFIXES, check_distinct_paths, check_output_folder, check_output_path, fail, \
        run_with_errors, show_warnings_as_lines
    from ..errors import MemoryBudgetError
    from .params import INITIAL_KINDS

    args = build_parser().parse_args(argv)

    def die(msg):
        fail(msg, prog=PROG)

    initial_file = args.initial if args.initial not in INITIAL_KINDS else None
    for path, what in ((args.part, "PART"), (args.offset, "OFFSET"), (args.fields, "--fields"),
                       (initial_file, "--initial"), (args.inner, "--inner")):
        if path and not os.path.isfile(path):
            die(f"{what} {path!r} does not exist — check the path")
    if (args.isosurface is None) != (args.isosurface_output is None):
        die("--isosurface and --isosurface-output go together — give both or neither")
    # checked here so that the error names these options, not --polymer whose material they change
    if args.latent_heat_value is not None and not (math.isfinite(args.latent_heat_value)
                                                   and args.latent_heat_value >= 0):
        die(f"--latent-heat-value must be a number >= 0 J/g, got {args.latent_heat_value:g} — give e.g. 95 "
            "(polypropylene) or 0 for none")
    if args.solidification_range is not None:
        low, high = args.solidification_range
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            die(f"--solidification-range must be LOW HIGH in °C with LOW < HIGH, got {low:g} {high:g} — give e.g. "
                "100 130 (polypropylene)")
    plots = [args.plot + suffix for suffix in ("_history.png", "_section.png", "_boundary.png")] if args.plot else []
    checked = [(args.report, "--report")] + [(path, "--plot") for path in plots]
    boundary = []
    if args.export_boundary:
        from .boundary_export import FORMATS, csv_path

        check_output_path(args.export_boundary, "--export-boundary", FORMATS, prog=PROG)
        boundary = [("--export-boundary", args.export_boundary),
                    ("--export-boundary's table", csv_path(args.export_boundary))]
        checked.append((csv_path(args.export_boundary), "--export-boundary's table"))
    for value, what in checked:
        if value:
            check_output_folder(value, what, prog=PROG)
    if args.isosurface_output:
        check_output_path(args.isosurface_output, "--isosurface-output", OUTPUT_SUFFIXES, prog=PROG)
    check_distinct_paths([("--report", args.report), ("--isosurface-output", args.isosurface_output)]
                         + [("--plot", path) for path in plots] + boundary,
                         [("PART", args.part), ("OFFSET", args.offset), ("--fields", args.fields),
                          ("--initial", initial_file), ("--inner", args.inner)], prog=PROG)
    show_warnings_as_lines(PROG)

    def job():
        from ..atomic_outputs import OutputSet
        from ..memory import peak_memory_mb
        from .optimize import evaluate
        from dataclasses import replace

        from .params import Material, ThermalParams, parse_section, polymer_material

        started = time.perf_counter()
        section = parse_section(args.section) if args.section else None
        lsq = False if args.no_lsq_start else (True if args.lsq_start else None)
        polymer = polymer_material(args.polymer_material)
        if args.polymer is not None:
            polymer = replace(polymer, k=args.polymer[0], rho=args.polymer[1], c=args.polymer[2])
        if args.latent_heat_value is not None:
            polymer = replace(polymer, latent_heat=1000.0 * args.latent_heat_value)
        if args.solidification_range is not None:
            polymer = replace(polymer, solidification_range=tuple(args.solidification_range))
        params = ThermalParams(cooling_time=args.cooling_time, steps=args.steps, ejection_temp=args.ejection_temp,
                               transition_temp=args.transition_temp, melt_temp=args.melt_temp,
                               mold_temp=args.mold_temp, initial_state="uniform" if initial_file else args.initial,
                               bounds=tuple(args.bounds), patch_size=args.patch_size,
                               voxel_size=args.voxel_size, section=section, max_iterations=args.iterations,
                               lsq_start=lsq, max_cells=args.max_cells, polymer=polymer,
                               steel=Material(*args.steel), w_temperature=args.w_temperature,
                               w_morphology=args.w_morphology, inner_offset=args.inner_offset,
                               latent_heat=args.latent_heat, mold_open_time=args.mold_open_time,
                               solver=args.solver)

        def progress(it, value):
            if not args.quiet:
                sys.stderr.write(f"{PROG}: iteration {it}: Q = {value.Q:.6f}\n")

        if args.inner is None and not args.quiet:
            sys.stderr.write(f"{PROG}: making A_tot,2, the part's inner offset at {params.inner_offset:g} mm (--inner "
                             "takes the offset run's own: varoffset --inner-offset D --inner-output MESH)\n")
        try:
            result = evaluate(args.part, args.offset, params, fields=args.fields, initial=initial_file,
                              callback=progress, inner=args.inner)
        except MemoryError as exc:
            if isinstance(exc, MemoryBudgetError):
                raise
            raise MemoryBudgetError("the thermal grid does not fit in memory — raise --voxel-size or use "
                                    "--section") from None
        with OutputSet() as files:
            outputs = {}
            if args.plot:
                from .plots import plot_boundary, plot_history, plot_section

                plot_history(result, files.path(plots[0]))
                plot_section(result, files.path(plots[1]))
                plot_boundary(result, files.path(plots[2]))
                outputs["plots"] = plots
            if args.export_boundary:
                from .boundary_export import export_boundary

                outputs["boundary"] = export_boundary(result, args.export_boundary, files)
            if args.isosurface is not None:
                from .heat_flux import flux_isosurface

                mesh = flux_isosurface(result, args.isosurface)
                mesh.export(files.path(args.isosurface_output))
                outputs["isosurface"] = {"path": args.isosurface_output, "flux_W_m2": args.isosurface,
                                         "triangles": int(len(mesh.faces))}
            from .boundary_export import SECTION_DEPTH_MM, boundary_elements

            heat = boundary_elements(result).totals()
            heat.update(section_depth_mm=SECTION_DEPTH_MM if result.grid.section is not None else None,
                        sign="positive out of the steel", over=f"the cycle (0, t_c], t_c = {params.cooling_time:g} s")
            timings = {k: round(v, 3) for k, v in result.timings_s.items()}
            timings["total"] = round(time.perf_counter() - started, 3)
            g = result.grid
            report = {
                "Q": result.Q, "Q_temperature": result.Q_temperature, "Q_morphology": result.Q_morphology,
                "iterations": result.iterations, "patches": int(result.problem.P),
                "patch_size_mm": params.patch_mm,
                "patch_temperatures": [round(float(v), 4) for v in result.patch_temperatures],
                "history": result.history,
                "lsq_Q_temperature": None if result.lsq is None else result.lsq["Q_temperature"],
                "grid": {"shape": list(g.shape), "voxel_size": g.h, "lo": [float(v) for v in g.lo],
                         "section": None if g.section is None else ["xyz"[g.section[0]], g.section[1]],
                         **{k: v for k, v in result.info.items() if k in ("cells", "polymer_cells", "boundary_faces",
                                                                        "cut_faces", "surface_faces",
                                                                        "inner_points")}},
                "simulation": {**{k: result.info[k] for k in ("initial", "steps_run", "dt_s", "uncrossed",
                                                              "penalty_time_s", "below_at_start",
                                                              "mean_crossing_time_s", "Q_rate", "Q_time",
                                                              "evaluations", "message")},
                               "solver": result.problem.system.solver, "latent_heat": params.latent_heat},
                "surfaces": {k: result.info[k] for k in ("A_tot_1", "A_tot_2", "measure_unit", "inner_offset",
                                                         "layout_patches")},
                "params": {k: v for k, v in params.as_dict().items() if k not in ("polymer", "steel")},
                "materials": {"polymer": params.polymer.__dict__, "steel": params.steel.__dict__},
                "boundary_heat": heat,
                "timings_s": timings, "peak_memory_mb": round(peak_memory_mb(), 1), "outputs": outputs,
            }
            if args.report:
                with files.open(args.report, "w") as fh:
                    json.dump(report, fh, indent=2, default=float)
            files.commit()
        if not args.quiet:
            sys.stderr.write(f"{PROG}: Q = {result.Q:.6f} (temperature {result.Q_temperature:.6f}, morphology "
                             f"{result.Q_morphology:.6f}), {result.iterations} iterations, {result.problem.P} "
                             f"patches, {g.n} cells, {timings['total']:.1f} s\n")
        return 0

    return run_with_errors(job, prog=PROG, flags=FLAGS)


if __name__ == "__main__":
    sys.exit(main())
