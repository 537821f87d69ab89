"""Run one offset job from files: the worker process of the host faces (FreeCAD).

A host whose Python cannot import the core's dependencies (Debian's FreeCAD)
writes the part and the options to files, starts this module in the project's
own environment and reads its progress from standard output::

    python -m varoffset_core.worker JOB.json      # one job, then exit
    python -m varoffset_core.worker --serve       # resident: one job per line of standard input

The job file is a JSON object:

``task`` : str, optional
    ``"offset"`` (the default) or ``"solid"``: the B-rep solid of a closed
    triangle mesh, one planar face per triangle
    (``varoffset_core.brep.build_solid``, numpy only), so that the host reads
    a finished, checked solid back instead of building it in its GUI thread.
``input`` : str
    The part: an ``.npz`` with ``vertices`` (n, 3) float64 mm and ``faces``
    (m, 3) int, or any file ``compute_offset`` reads (STL, OBJ, PLY, OFF, 3MF,
    STEP).
``params`` : dict, optional
    ``OffsetParams`` fields by name (unknown names are an error).
``output`` : str
    Where to write the offset: an ``.npz`` with ``vertices`` (n, 3) float64 mm
    and ``faces`` (m, 3) int64 (plus ``inner_vertices`` and ``inner_faces``
    when the inner offset was made), or a mesh file (``.stl``, ``.ply``,
    ``.obj``, ``.off``).
``inner_output`` : str, optional
    Where to write the inner offset as a mesh file (with a mesh-file ``output``).
``report`` : str, optional
    Where to write ``result.report`` as JSON (a ``"solid"`` job: what was built,
    ``{"built", "status", "solids", "faces", "seconds"}``).
``voxel_size`` : float
    A ``"solid"`` job's voxel size (mm): the scale of its repair and checks.
    Its ``input`` is an ``.npz`` mesh, its ``output`` a ``.brep`` file, written
    only when the solid was built.

Standard output carries one message per line, each a keyword and its values
separated by single spaces:

``varoffset-progress STAGE FRACTION``
    ``STAGE`` one of ``varoffset_core.progress.STAGES``, ``FRACTION`` in [0, 1].
``varoffset-warning MESSAGE``
    A warning of the core (the rest of the line).
``varoffset-notice TEXT``
    Something to tell the user now (numba compiling the kernels, once).
``varoffset-done OUTPUT``
    The output files are complete.

With ``--serve`` the worker first prints ``varoffset-ready VERSION PID`` (the
``varoffset_core`` version), then reads one job object per line of standard
input and ends each job with ``varoffset-done OUTPUT`` or ``varoffset-failed
CODE MESSAGE`` (``CODE`` as the exit codes below; an internal failure's
traceback comes before it as ``varoffset-detail LINE`` lines). It keeps its
imports and numba's loaded kernels between jobs, exits 0 at the end of
standard input, and 143 on SIGTERM (the host's cancel).

Exit codes: 0 done; 2 bad job or input (the last line on standard error is
``varoffset-worker: error: WHAT IS WRONG — WHAT TO DO``); 3 the offset failed
its own self-check; 1 an internal failure (a traceback, then that line);
130/143 SIGINT/SIGTERM. The outputs are written all together or not at all;
the host cancels by killing the process (SIGTERM removes partial files).
"""

from __future__ import annotations

import json
import os
import sys
import traceback
import warnings

PROG = "varoffset-worker"
PROGRESS_STEP = 0.01
NPZ_SUFFIX = ".npz"
MESH_SUFFIXES = (".stl", ".ply", ".obj", ".off")
JOB_KEYS = ("task", "input", "params", "output", "inner_output", "report", "voxel_size")
TASKS = ("offset", "solid")
SOLID_SUFFIX = ".brep"


class _ProgressLines:
    """A progress callback printing ``varoffset-progress STAGE FRACTION`` at most every ``PROGRESS_STEP``."""

    def __init__(self, stream):
        self.stream = stream
        self.last = (None, -1.0)

    def __call__(self, stage: str, fraction: float) -> None:
        last_stage, last_fraction = self.last
        if stage == last_stage and fraction < 1.0 and fraction - last_fraction < PROGRESS_STEP:
            return
        self.last = (stage, fraction)
        self.stream.write(f"varoffset-progress {stage} {fraction:.4f}\n")
        self.stream.flush()


def read_job(path: str) -> dict:
    """Read and check a job file.

    Raises
    ------
    InputError
        The file is missing or not a JSON object, a key is unknown or missing,
        or an output path has an unknown extension.
    """
    from .errors import InputError

    if not os.path.isfile(path):
        raise InputError(f"job file {path!r} does not exist — give the JSON file the host wrote")
    try:
        with open(path, encoding="utf-8") as fh:
            job = json.load(fh)
    except (OSError, ValueError) as exc:
        raise InputError(f"job file {path!r} is not readable JSON ({exc}) — rewrite it") from exc
    return check_job(job, f"job file {path!r}")


def check_job(job, where: str = "the job") -> dict:
    """Check a job object (see the module docstring); ``where`` names it in messages.

    Raises
    ------
    InputError
    """
    from .errors import InputError

    if not isinstance(job, dict):
        raise InputError(f"{where} holds a {type(job).__name__}, not an object — see "
                         "python -m varoffset_core.worker --help")
    unknown = sorted(set(job) - set(JOB_KEYS))
    if unknown:
        raise InputError(f"{where} has unknown key(s) {', '.join(unknown)} — known: {', '.join(JOB_KEYS)}")
    for key in ("input", "output"):
        if not isinstance(job.get(key), str):
            raise InputError(f"{where} needs {key!r} as a path string — add it (see python -m "
                             "varoffset_core.worker --help)")
    task = job.get("task", "offset")
    if task not in TASKS:
        raise InputError(f"{where} has the task {task!r} — use one of {', '.join(TASKS)}")
    suffix = os.path.splitext(job["output"])[1].lower()
    if task == "solid":
        size = job.get("voxel_size")
        if isinstance(size, bool) or not isinstance(size, (int, float)) or not size > 0:
            raise InputError(f"{where}: a solid job needs 'voxel_size' as a positive number of mm, got {size!r} — "
                             "give the offset's voxel size")
        if suffix != SOLID_SUFFIX or os.path.splitext(job["input"])[1].lower() != NPZ_SUFFIX:
            raise InputError(f"{where}: a solid job reads an .npz mesh and writes a .brep, not {job['input']!r} -> "
                             f"{job['output']!r} — give 'input' MESH.npz and 'output' SOLID.brep")
        if job.get("params") or job.get("inner_output"):
            raise InputError(f"{where}: a solid job takes no 'params' or 'inner_output' — drop them")
    elif suffix not in (NPZ_SUFFIX,) + MESH_SUFFIXES:
        raise InputError(f"job output {job['output']!r} has an unknown extension {suffix or '(none)'!r} — use "
                         + ", ".join((NPZ_SUFFIX,) + MESH_SUFFIXES))
    elif job.get("inner_output") is not None and suffix == NPZ_SUFFIX:
        raise InputError("job has 'inner_output' beside an .npz 'output' — the .npz holds the inner offset already; "
                         "drop 'inner_output'")
    from .atomic_outputs import check_distinct, check_writable

    for key in ("output", "inner_output", "report"):
        if job.get(key):
            check_writable(job[key], f"job {key}")
    check_distinct([(f"job {key}", job.get(key)) for key in ("output", "inner_output", "report")],
                   [("job input", job["input"])])
    return job


def _read_input(path: str):
    """The part as ``(vertices, faces)`` from an ``.npz``, else the path itself for ``compute_offset``."""
    import numpy as np

    from .errors import InputError

    if os.path.splitext(path)[1].lower() != NPZ_SUFFIX:
        return path
    if not os.path.isfile(path):
        raise InputError(f"input file {path!r} does not exist — check the path")
    with np.load(path, allow_pickle=False) as data:
        missing = [k for k in ("vertices", "faces") if k not in data.files]
        if missing:
            raise InputError(f"input {path!r} lacks the array(s) {', '.join(missing)} — write 'vertices' (n, 3) "
                             "and 'faces' (m, 3)")
        vertices = np.asarray(data["vertices"], dtype=np.float64)
        faces = np.asarray(data["faces"], dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(f"input {path!r} has vertices {vertices.shape} and faces {faces.shape} — need (n, 3) "
                         "and (m, 3)")
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise InputError(f"input {path!r} has face indices outside 0..{len(vertices) - 1} — rewrite the mesh")
    return vertices, faces


def _write_output(job: dict, result) -> None:
    """Write the job's outputs all together or not at all (``atomic_outputs``)."""
    import numpy as np

    from .atomic_outputs import OutputSet
    from .mesh_files import write_mesh

    output = job["output"]
    with OutputSet() as outputs:
        if os.path.splitext(output)[1].lower() == NPZ_SUFFIX:
            arrays = {"vertices": np.asarray(result.vertices, dtype=np.float64),
                      "faces": np.asarray(result.faces, dtype=np.int64)}
            if result.inner is not None:
                arrays["inner_vertices"] = np.asarray(result.inner[0], dtype=np.float64)
                arrays["inner_faces"] = np.asarray(result.inner[1], dtype=np.int64)
            with outputs.open(output, "wb") as fh:
                np.savez(fh, **arrays)
        else:
            write_mesh(outputs.path(output), result.vertices, result.faces)
            if job.get("inner_output") and result.inner is not None:
                write_mesh(outputs.path(job["inner_output"]), *result.inner)
        if job.get("report"):
            with outputs.open(job["report"], "w", encoding="utf-8") as fh:
                json.dump(result.report, fh, indent=1)
        outputs.commit()


class _NoticeLines:
    """A text stream for ``command_line.compilation_notice``: its line becomes ``varoffset-notice TEXT``."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, text: str) -> None:
        text = " ".join(text.replace("\r", " ").split())
        if text.startswith(f"{PROG}:"):
            text = text[len(PROG) + 1:].strip()
        if text:
            self.stream.write(f"varoffset-notice {text}\n")

    def flush(self) -> None:
        self.stream.flush()


_NOTICE = []


def _announce_compilation(stream) -> None:
    """Register, once per process, numba's ``numba:compile`` listener writing ``varoffset-notice`` lines."""
    if _NOTICE:
        _NOTICE[0].stream = stream
        return
    from numba.core import event

    from .command_line import compilation_notice

    lines = _NoticeLines(stream)
    event.register("numba:compile", compilation_notice(stream=lines, prog=PROG))
    _NOTICE.append(lines)


def run_solid_job(job: dict, stream=None) -> dict:
    """Run a checked ``"solid"`` job: write the BREP (when it can be built) and the report; return the report."""
    from .atomic_outputs import OutputSet
    from .brep import SolidError, build_solid

    stream = stream if stream is not None else sys.stdout
    progress = _ProgressLines(stream)
    progress("solid", 0.0)
    vertices, faces = _read_input(job["input"])
    try:
        text, info = build_solid(vertices, faces, float(job["voxel_size"]))
        info["built"] = True
    except SolidError as exc:
        text, info = None, {"built": False, "status": str(exc), "solids": 0, "faces": 0, "seconds": 0.0}
    with OutputSet() as outputs:
        if text is not None:
            with outputs.open(job["output"], "w", encoding="ascii", newline="\n") as fh:
                fh.write(text)
        if job.get("report"):
            with outputs.open(job["report"], "w", encoding="utf-8") as fh:
                json.dump(info, fh, indent=1)
        outputs.commit()
    progress("solid", 1.0)
    return info


def run_job(job: dict, stream=None) -> None:
    """Run a checked job (see the module docstring), printing the protocol lines to ``stream``."""
    stream = stream if stream is not None else sys.stdout
    if job.get("task", "offset") == "solid":
        run_solid_job(job, stream)
        stream.write(f"varoffset-done {job['output']}\n")
        stream.flush()
        return
    from .params import OffsetParams
    from .pipeline import compute_offset

    _announce_compilation(stream)
    params = OffsetParams.from_mapping(job.get("params") or {})

    def show_warning(message, category, filename, lineno, file=None, line=None):
        text = " ".join(str(message).split())
        stream.write(f"varoffset-warning {text}\n")
        stream.flush()

    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = show_warning
        result = compute_offset(_read_input(job["input"]), params, progress=_ProgressLines(stream),
                                keep_grids=False)
    _write_output(job, result)
    stream.write(f"varoffset-done {job['output']}\n")
    stream.flush()


def _fail(message: str, code: int) -> int:
    sys.stderr.write(f"{PROG}: error: {message}\n")
    sys.stderr.flush()
    return code


def _outcome(run) -> tuple:
    """Run ``run()``; return ``(exit code, one-line message, traceback)``.

    The code is ``command_line.exit_code_for``'s (the module docstring's exit
    codes); the traceback (text) is that of an internal failure (code 1), else empty.
    """
    from .command_line import EXIT_INTERNAL, NOTHING_WRITTEN, exit_code_for

    try:
        run()
    except Exception as exc:  # every failure becomes a code and one line; an internal one keeps its traceback
        code = exit_code_for(exc)
        if code == EXIT_INTERNAL:
            return code, f"internal failure {type(exc).__name__}: {exc} — please report it with the job file", \
                traceback.format_exc()
        if isinstance(exc, MemoryError):
            return code, "ran out of memory — lower the resolution or raise the voxel size", ""
        if isinstance(exc, OSError):
            where = f" {exc.filename!r}" if exc.filename else ""
            return code, (f"cannot read or write{where}: {exc.strerror or exc} ({NOTHING_WRITTEN}) — check the "
                          "path and the free disk space"), ""
        return code, " ".join(str(exc).split()), ""
    except BaseException as exc:  # KeyboardInterrupt and Terminated (SIGTERM)
        code = exit_code_for(exc)
        if code == EXIT_INTERNAL:
            raise
        return code, f"interrupted ({NOTHING_WRITTEN}) — run the job again", ""
    return 0, "", ""


def serve(stdin=None, stdout=None) -> int:
    """The resident worker (``--serve``): one job object per line of ``stdin``, until its end.

    Prints ``varoffset-ready VERSION PID`` once the core is imported, then per
    job its protocol lines and ``varoffset-done OUTPUT`` or ``varoffset-failed
    CODE MESSAGE``. Returns 0 at the end of input, 130/143 when interrupted.
    """
    from . import __version__
    from . import pipeline  # noqa: F401 (imported once, before the first job)
    from .atomic_outputs import Terminated
    from .errors import InputError

    stdin = stdin if stdin is not None else sys.stdin
    stdout = stdout if stdout is not None else sys.stdout
    stdout.write(f"varoffset-ready {__version__} {os.getpid()}\n")
    stdout.flush()
    try:
        for line in stdin:
            if not line.strip():
                continue

            def job():
                try:
                    request = json.loads(line)
                except ValueError as exc:
                    raise InputError(f"job line is not JSON ({exc}) — send one JSON object per line") from exc
                run_job(check_job(request), stdout)

            code, message, details = _outcome(job)
            if code:
                for detail in details.splitlines():
                    stdout.write(f"varoffset-detail {detail}\n")
                stdout.write(f"varoffset-failed {code} {message}\n")
                stdout.flush()
                if code in (130, 143):
                    return code
    except Terminated:
        return 143
    except KeyboardInterrupt:
        return 130
    return 0


def main(argv=None) -> int:
    """Entry point: ``python -m varoffset_core.worker JOB.json`` or ``--serve``; returns the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1 or argv[0] in ("-h", "--help"):
        sys.stdout.write(__doc__)
        return 0 if argv and argv[0] in ("-h", "--help") else _fail(
            "expected one argument, the job file or --serve — run: python -m varoffset_core.worker JOB.json", 2)
    from .atomic_outputs import raise_on_sigterm

    raise_on_sigterm()
    if argv[0] == "--serve":
        return serve()
    code, message, details = _outcome(lambda: run_job(read_job(argv[0])))
    if details:
        sys.stderr.write(details)
    return _fail(message, code) if code else 0


if __name__ == "__main__":
    from .command_line import exit_after

    exit_after(main)
