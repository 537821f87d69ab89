"""Run one command in a cold process under a time and memory limit, measured from outside.

Wall time is taken around the process (start to reaped exit). Peak memory is the
largest sum, over the polls every ``poll_s``, of the resident-set high-water marks
(``VmHWM`` in ``/proc/PID/status``) of the process and all its live descendants,
so a peak between two polls is not missed. The ``wait4`` maximum resident set is
not used: a child spawned with ``vfork`` inherits the high-water mark of the
parent that spawned it (a large test runner would be counted as the command).
The memory limit is enforced on that sum by killing the process group; an
address-space limit (``ulimit -v``) is not used because numba, LLVM and TBB
reserve far more virtual memory than they touch.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import tempfile
import threading
import time

import psutil

OK = "ok"
TIMEOUT = "timeout"
OUT_OF_MEMORY = "out of memory"
CRASH = "crash"
ERROR = "error"


@dataclasses.dataclass
class Measurement:
    """What one limited run did.

    Attributes
    ----------
    status : str
        ``ok``, ``timeout``, ``out of memory``, ``crash`` (killed by a signal) or ``error`` (non-zero exit).
    wall_s : float, s
        Wall time from start to exit (or to the kill).
    peak_rss_mb : float, MiB
        Peak resident memory of the process tree.
    returncode : int or None
        Exit code; negative for a signal; None when killed by us.
    message : str
        Why it failed: the limit hit, or the last line the process wrote on stderr.
    cpu_s : float, s
        User plus system CPU time of the process (and the children it waited for).
    """

    status: str
    wall_s: float
    peak_rss_mb: float
    returncode: int | None
    message: str = ""
    cpu_s: float = 0.0


def _high_water_bytes(process: psutil.Process) -> int:
    """Peak resident bytes of one process's current program (``VmHWM``), else its resident bytes now."""
    try:
        with open(f"/proc/{process.pid}/status", "rb") as status:
            for line in status:
                if line.startswith(b"VmHWM:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return process.memory_info().rss
    except psutil.Error:
        return 0


def _tree_rss(process: psutil.Process) -> int:
    """Summed peak resident bytes of a process and its live descendants (0 once it is gone)."""
    try:
        members = [process] + process.children(recursive=True)
    except psutil.Error:
        return 0
    return sum(_high_water_bytes(member) for member in members)


def _kill_group(pid: int) -> None:
    try:
        os.killpg(pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _last_line(data: bytes) -> str:
    lines = [line.strip() for line in data.decode("utf-8", "replace").splitlines() if line.strip()]
    return lines[-1][:300] if lines else ""


def run_limited(command, *, timeout_s: float, memory_limit_mb: float, cwd=None, env=None,
                poll_s: float = 0.02) -> Measurement:
    """Run ``command`` in a new process group and measure it from outside.

    Parameters
    ----------
    command : sequence of str
        The program and its arguments.
    timeout_s : float, s
        Wall time after which the process group is killed (status ``timeout``).
    memory_limit_mb : float, MiB
        Summed resident memory after which the process group is killed (status ``out of memory``).
    cwd, env
        As for ``subprocess.Popen``.
    poll_s : float, s
        Memory polling interval.

    Returns
    -------
    Measurement
    """
    with tempfile.TemporaryFile() as stderr_file:
        start = time.perf_counter()
        proc = subprocess.Popen(list(command), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=stderr_file, cwd=cwd, env=env, start_new_session=True)
        exit_info = {}

        def reap():
            _, status, rusage = os.wait4(proc.pid, 0)
            exit_info["end"] = time.perf_counter()
            exit_info["status"] = status
            exit_info["cpu"] = rusage.ru_utime + rusage.ru_stime
        waiter = threading.Thread(target=reap, daemon=True)
        waiter.start()
        watched = psutil.Process(proc.pid)
        peak = 0
        verdict = None
        while waiter.is_alive():
            peak = max(peak, _tree_rss(watched))
            elapsed = time.perf_counter() - start
            if peak > memory_limit_mb * 2**20:
                verdict = (OUT_OF_MEMORY, f"resident memory above {memory_limit_mb / 1024:g} GiB")
            elif elapsed > timeout_s:
                verdict = (TIMEOUT, f"no result within {timeout_s:g} s")
            if verdict:
                _kill_group(proc.pid)
                break
            waiter.join(poll_s)
        waiter.join()
        _kill_group(proc.pid)  # descendants left behind by a finished process
        proc.returncode = os.waitstatus_to_exitcode(exit_info["status"])
        wall = exit_info["end"] - start
        peak_mb = peak / 2**20
        cpu = exit_info["cpu"]
        stderr_file.seek(0)
        last = _last_line(stderr_file.read())
    if verdict:
        return Measurement(verdict[0], wall, peak_mb, None, verdict[1], cpu)
    if proc.returncode < 0:
        name = signal.Signals(-proc.returncode).name
        why = "killed by the kernel (out of memory?)" if proc.returncode == -signal.SIGKILL else last
        return Measurement(CRASH, wall, peak_mb, proc.returncode, f"{name}: {why}".strip(": "), cpu)
    if proc.returncode != 0:
        return Measurement(ERROR, wall, peak_mb, proc.returncode, last or f"exit code {proc.returncode}", cpu)
    return Measurement(OK, wall, peak_mb, 0, "", cpu)
