"""``python -m meshlab_plugin INPUT``: the variable offset as a MeshLab project.

Reads the part as the ``varoffset`` command does (or, for other formats, with
pymeshlab), applies the filter (``run_variable_offset``) and
saves a MeshLab project (``.mlp``) whose layers are each saved to their own
PLY file beside it (a project only refers to mesh files), plus the offset mesh
alone if asked. The project opens on the part with its thickness colours: the
other layers are saved hidden (``save_project``). Progress goes to standard
error (``varoffset_core.progress.stage_progress``: a bar on a terminal, else one
line per stage; ``--quiet``: none); the stages are ``load``, the core's
(``varoffset_core.progress.STAGES``), the filter's (``filter.MESHLAB_STAGES``)
and ``save``.
Options and exit codes are those of the ``varoffset`` command:
0 success; 2 bad arguments or input, with the last stderr line
``meshlab_plugin: error: WHAT IS WRONG — WHAT TO DO``; 3 the offset failed its
self-check; 1 an internal failure; 130/143 interrupted. The project and its
layer files are written all together or not at all; the input never.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from xml.sax.saxutils import escape as xml_escape

from varoffset_core.command_line import (OUTPUT_SUFFIXES, CommandParser, add_offset_options, announce_compilation,
                                         check_distinct_paths, check_output_folder, check_output_path, fail,
                                         params_from_args, run_with_errors, show_warnings_as_lines)

from .filter import LAYER_INNER, LAYER_MEDIAL, LAYER_OFFSET

PROG = "meshlab_plugin"
PROJECT_SUFFIXES = (".mlp",)
INPUT_LAYER_FILE = "part"


def build_parser() -> argparse.ArgumentParser:
    """The ``meshlab_plugin`` argument parser."""
    parser = CommandParser(
        prog=PROG,
        description="Variable offset solid around a molded part, cut along its outer medial axis, saved as a "
                    "MeshLab project with the layers variable_offset, inner_offset (with --inner-offset), "
                    "medial_axis, and the part coloured by its wall thickness. Lengths in mm.",
        epilog="Exit codes: 0 success, 2 bad arguments or input, 3 the self-check of the offset failed, 1 internal "
               "failure, 130/143 interrupted.")
    parser.add_argument("input", metavar="INPUT", help="part: STL, OBJ, PLY, OFF, 3MF or STEP (read as varoffset "
                                                       "reads them), or another mesh file pymeshlab reads")
    parser.add_argument("--project", metavar="OUT.mlp",
                        help="MeshLab project to write; every layer goes to OUT_<layer>.ply beside it "
                             "(default: INPUT's name + _varoffset.mlp in the current folder)")
    parser.add_argument("-o", "--output", metavar="OUTPUT", help="also write the offset mesh alone: .stl, .ply, "
                                                                 ".obj or .off")
    add_offset_options(parser)
    parser.add_argument("--report", metavar="REPORT.json", help="write the run's figures as JSON")
    parser.add_argument("--quiet", action="store_true",
                        help="no progress (a bar on a terminal, else one line per stage on stderr) and no summary")
    return parser


def layer_file_name(project: str, label: str) -> str:
    """Path of a layer's mesh file beside the project: ``<project stem>_<label>.ply``."""
    stem = os.path.splitext(project)[0]
    return f"{stem}_{re.sub(r'[^A-Za-z0-9_.-]+', '_', label)}.ply"


def planned_layer_files(project: str) -> list:
    """The layer files a run may write beside ``project``, to check them against the input before the work."""
    return [layer_file_name(project, label) for label in (INPUT_LAYER_FILE, LAYER_OFFSET, LAYER_INNER, LAYER_MEDIAL)]


def save_project(ms, project: str, input_id: int, outputs, shown=None) -> list:
    """Save every layer to its own PLY beside ``project``, then the project, keeping the current layer.

    Every file goes to a temporary path of ``outputs`` (an ``atomic_outputs.OutputSet``),
    and the project's references are those of the final layer files, so the caller's
    ``outputs.commit()`` puts a consistent project in place. The project shows the layers
    ``shown`` and hides the others (MeshLab's eye in the layer dialog), without changing
    the set's own visibility.

    Parameters
    ----------
    ms : pymeshlab.MeshSet
    project : str
        ``.mlp`` path.
    input_id : int
        The part's layer, saved as ``<stem>_part.ply`` (its label, the source file name, is kept).
    outputs : varoffset_core.atomic_outputs.OutputSet
    shown : collection of int, optional
        Ids of the layers visible when the project opens; default: the part alone, so its
        thickness colours are what one sees first.

    Returns
    -------
    list of str
        The files to be written, the project last.
    """
    from varoffset_core.atomic_outputs import resolved

    shown = {input_id} if shown is None else set(shown)
    current = ms.current_mesh_id()
    written, final_name, visible = [], {}, {}
    project_folder = os.path.dirname(resolved(project))
    for layer in ms:
        path = layer_file_name(project, INPUT_LAYER_FILE if layer.id() == input_id else layer.label())
        if path in written:
            path = layer_file_name(project, f"{layer.label()}_{layer.id()}")
        temporary = outputs.path(path)
        ms.set_current_mesh(layer.id())
        ms.save_current_mesh(temporary)
        final_name[os.path.basename(temporary)] = os.path.relpath(resolved(path), project_folder)
        visible[os.path.basename(temporary)] = layer.id() in shown
        written.append(path)
    ms.set_current_mesh(current)
    temporary_project = outputs.path(project)
    ms.save_project(temporary_project)
    with open(temporary_project, encoding="utf-8") as fh:
        text = fh.read()

    def final_layer(match):
        element = match.group(0)
        reference = re.search(r'filename="([^"]*)"', element)
        key = os.path.basename(reference.group(1)) if reference else None
        if key not in final_name:
            return element
        element = element.replace(reference.group(0),
                                  f'filename="{xml_escape(final_name[key], {chr(34): "&quot;"})}"')
        flag = f'visible="{int(visible[key])}"'
        if re.search(r'\bvisible="[^"]*"', element):
            return re.sub(r'\bvisible="[^"]*"', flag, element)
        return re.sub(r"\s*(/?>)$", lambda end: f" {flag}{end.group(1)}", element)

    text = re.sub(r"<MLMesh\b[^>]*>", final_layer, text)
    with open(temporary_project, "w", encoding="utf-8") as fh:
        fh.write(text)
    return written + [project]


def load_input(path: str):
    """The part as a one-layer ``pymeshlab.MeshSet``, and as the core reads it when it can.

    A file the ``varoffset`` command reads (``MESH_SUFFIXES``, ``STEP_SUFFIXES``) is read by
    ``load_part_file``, as that command does (units included), and the layer is made from those
    vertices merged (``merge_coincident_vertices``); the mesh read goes to the filter as its
    ``part``, so the offset is the command line's to the last bit (pymeshlab's STL reader would
    round an ASCII STL's coordinates to float32). Other files are read by pymeshlab alone.

    Returns
    -------
    ms : pymeshlab.MeshSet
        The part as its current (only) layer, labelled with the file name.
    part : (varoffset_core.mesh_files.LoadedMesh, str) or None
        ``load_part_file``'s mesh and units, for ``run_variable_offset(..., part=part)``.

    Raises
    ------
    varoffset_core.InputError
    """
    import pymeshlab

    from varoffset_core import InputError
    from varoffset_core.mesh_input import MESH_SUFFIXES, STEP_SUFFIXES, load_part_file, merge_coincident_vertices

    ms = pymeshlab.MeshSet()
    if os.path.splitext(path)[1].lower() in MESH_SUFFIXES + STEP_SUFFIXES:
        mesh, units = load_part_file(path)
        vertices, faces = merge_coincident_vertices(mesh.vertices, mesh.faces)
        ms.add_mesh(pymeshlab.Mesh(vertices, faces.astype("int32")), os.path.basename(path))
        return ms, (mesh, units)
    try:
        ms.load_new_mesh(os.path.abspath(path))
    except pymeshlab.PyMeshLabException as exc:
        raise InputError(f"pymeshlab cannot read {path!r} ({' '.join(str(exc).split())}) — give an STL, OBJ, "
                         "PLY, OFF, 3MF or STEP file, or another mesh format pymeshlab reads") from None
    return ms, None


def main(argv=None) -> int:
    """Entry point of ``python -m meshlab_plugin``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not os.path.isfile(args.input):
        fail(f"input {args.input!r} does not exist — give the path of a mesh file", prog=PROG)
    project = args.project or os.path.splitext(os.path.basename(args.input))[0] + "_varoffset.mlp"
    check_output_path(project, "--project", PROJECT_SUFFIXES, prog=PROG)
    if args.output:
        check_output_path(args.output, "--output", OUTPUT_SUFFIXES, prog=PROG)
    if args.report:
        check_output_path(args.report, "--report", (".json",), prog=PROG)
    layer_files = planned_layer_files(project)
    for path in layer_files:
        check_output_folder(path, "layer file", prog=PROG)
    check_distinct_paths([("--project", project), ("--output", args.output), ("--report", args.report)]
                         + [("layer file", path) for path in layer_files], [("INPUT", args.input)], prog=PROG)
    show_warnings_as_lines(PROG)
    if not args.quiet:
        announce_compilation(PROG)

    def job():
        from varoffset_core.atomic_outputs import OutputSet
        from varoffset_core.progress import report, stage_progress

        params = params_from_args(args)
        progress = stage_progress(PROG, args.quiet)
        finished = False
        try:
            report(progress, "load", 0.0)
            from .filter import run_variable_offset

            ms, part = load_input(args.input)
            report(progress, "load", 1.0)
            run = run_variable_offset(ms, params, progress, source=args.input, part=part)
            report(progress, "save", 0.0)
            with OutputSet() as outputs:
                written = save_project(ms, project, run.input_id, outputs)
                if args.output:
                    ms.save_current_mesh(outputs.path(args.output))
                if args.report:
                    with outputs.open(args.report, "w") as fh:
                        json.dump(run.report, fh, indent=2)
                outputs.commit()
            report(progress, "save", 1.0)
            finished = True
        finally:
            if progress is not None:
                progress.close(finished)
        if not args.quiet:
            r = run.report
            sys.stderr.write(
                f"{PROG}: {r['output']['triangles']} triangles, thickness {r['thickness']['min'] or 0:.2f}–"
                f"{r['thickness']['max'] or 0:.2f} mm, radius {r['radius']['min']:.2f}–{r['radius']['max']:.2f} mm, "
                f"{r['timings_s']['total']:.1f} s -> {project} ({len(written) - 1} layer files)\n")
        return 0

    return run_with_errors(job, prog=PROG)


if __name__ == "__main__":
    sys.exit(main())
