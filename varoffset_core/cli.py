"""The ``varoffset`` command line.

Exit codes: 0 success; 2 bad arguments or bad input (the last line on stderr is
``varoffset: error: WHAT IS WRONG — WHAT TO DO``); 3 the run's own self-check
failed; 1 an internal failure; 130/143 interrupted by SIGINT/SIGTERM. The input
is never written; the output files are written all together or not at all.
Progress goes to standard error (``progress.stage_progress``): a bar on a
terminal, else one line per stage (the core's ``progress.STAGES``, then
``save``) for logs; ``--quiet``: none, and no summary line.
The pieces every command line shares (the parser, the error line, output
checks, the offset options) are in ``command_line``.
"""

from __future__ import annotations

import argparse
import json
import sys

from .atomic_outputs import OutputSet
from .command_line import (CommandParser, add_offset_options, announce_compilation, check_distinct_paths,
                           check_output_folder, check_output_path, exit_after, fail, params_from_args,
                           run_with_errors, show_warnings_as_lines)

PROG = "varoffset"


def build_parser() -> argparse.ArgumentParser:
    """The ``varoffset`` argument parser."""
    parser = CommandParser(
        prog=PROG,
        description="Variable offset solid around a molded part, following its wall thickness and cut along "
                    "its outer medial axis. Lengths in mm.",
        epilog="Exit codes: 0 success, 2 bad arguments or input, 3 the self-check of the offset failed, 1 internal "
               "failure, 130/143 interrupted. Output files are written all together or not at all.")
    parser.add_argument("input", metavar="INPUT", help="part: STL, OBJ, PLY, OFF, 3MF or STEP")
    parser.add_argument("-o", "--output", required=True, metavar="OUTPUT",
                        help="offset mesh: .stl, .ply, .obj or .off")
    add_offset_options(parser)
    parser.add_argument("--inner-output", metavar="PATH", help="where to write the inner offset mesh")
    parser.add_argument("--report", metavar="REPORT.json", help="write the run's figures as JSON")
    parser.add_argument("--fields", metavar="FIELDS.npz", help="write the grids and samples as NPZ")
    parser.add_argument("--quiet", action="store_true",
                        help="no progress (a bar on a terminal, else one line per stage on stderr) and no summary")
    return parser


def write_outputs(args, result) -> None:
    """Write the offset mesh and whichever of the inner offset, report and fields were asked, all or none."""
    from .mesh_files import write_mesh

    with OutputSet() as outputs:
        write_mesh(outputs.path(args.output), result.vertices, result.faces)
        if args.inner_output and result.inner is not None:
            write_mesh(outputs.path(args.inner_output), *result.inner)
        if args.report:
            with outputs.open(args.report, "w") as fh:
                json.dump(result.report, fh, indent=2)
        if args.fields:
            from .fields_io import write_fields

            write_fields(outputs.path(args.fields), result.fields)
        outputs.commit()


def check_arguments(args) -> None:
    """Exit 2 on arguments that cannot work, before the input is read or a kernel loads."""
    check_output_path(args.output, prog=PROG)
    if (args.inner_offset is None) != (args.inner_output is None):
        fail("--inner-offset and --inner-output go together — give both or neither", prog=PROG)
    if args.inner_output:
        check_output_path(args.inner_output, "--inner-output", prog=PROG)
    for name in ("report", "fields"):
        if getattr(args, name):
            check_output_folder(getattr(args, name), f"--{name}", prog=PROG)
    check_distinct_paths([("--output", args.output), ("--inner-output", args.inner_output),
                          ("--report", args.report), ("--fields", args.fields)], [("INPUT", args.input)], prog=PROG)


def main(argv=None) -> int:
    """Entry point of ``varoffset``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    check_arguments(args)
    show_warnings_as_lines(PROG)
    if not args.quiet:
        announce_compilation(PROG)

    def job():
        from .pipeline import compute_offset
        from .progress import report, stage_progress

        params = params_from_args(args)
        progress = stage_progress(PROG, args.quiet)
        finished = False
        try:
            result = compute_offset(args.input, params, progress=progress, keep_grids=bool(args.fields))
            report(progress, "save", 0.0)
            write_outputs(args, result)
            report(progress, "save", 1.0)
            finished = True
        finally:
            if progress is not None:
                progress.close(finished)
        if not args.quiet:
            r = result.report
            sys.stderr.write(
                f"{PROG}: {r['output']['triangles']} triangles, thickness {r['thickness']['min'] or 0:.2f}–"
                f"{r['thickness']['max'] or 0:.2f} mm, radius {r['radius']['min']:.2f}–{r['radius']['max']:.2f} mm, "
                f"{r['timings_s']['total']:.1f} s -> {args.output}\n")
        return 0

    return run_with_errors(job, prog=PROG)


def console_main() -> None:
    """The ``varoffset`` console script and ``python -m varoffset_core``: ``main()`` through ``exit_after``."""
    exit_after(main)


if __name__ == "__main__":
    console_main()
