"""Memory planning: estimate a run before allocating, and measure its peak."""

from __future__ import annotations

import os
import resource

from .errors import MemoryBudgetError

BYTES_PER_VOXEL = 52
BYTES_PER_SAMPLE = 600
BASE_BYTES = 300 * 2 ** 20
AVAILABLE_SHARE = 0.8


def available_memory_bytes() -> int:
    """Memory available to new allocations (Linux ``MemAvailable``, else free pages)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def estimate_run_bytes(num_voxels: int, surface_voxels: float) -> int:
    """Peak memory of a run, in bytes.

    Parameters
    ----------
    num_voxels : int
        Grid nodes.
    surface_voxels : float
        Expected number of surface samples (about 1.5 per surface voxel).
    """
    return int(BASE_BYTES + BYTES_PER_VOXEL * num_voxels + BYTES_PER_SAMPLE * surface_voxels)


def check_memory(estimate: int, max_memory_gb: float | None, what: str) -> None:
    """Refuse a run estimated above the limit.

    Parameters
    ----------
    estimate : int
        Bytes.
    max_memory_gb : float or None
        User limit in GiB; default 80% of the available memory.
    what : str
        Description of the grid, for the message.

    Raises
    ------
    MemoryBudgetError
    """
    if max_memory_gb is not None:
        limit = max_memory_gb * 2 ** 30
        source = f"--max-memory-gb {max_memory_gb:g}"
    else:
        limit = AVAILABLE_SHARE * available_memory_bytes()
        source = f"80% of the {available_memory_bytes() / 2 ** 30:.1f} GiB available"
    if estimate > limit:
        raise MemoryBudgetError(f"{what} would need about {estimate / 2 ** 30:.1f} GiB, more than {source} — "
                                "lower --resolution or raise --voxel-size")


def peak_memory_mb() -> float:
    """Peak resident memory of this process so far, MiB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
