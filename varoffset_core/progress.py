"""Progress reporting shared by the stages.

A progress callback is ``progress(stage: str, fraction: float)`` with
``fraction`` in [0, 1]. Whatever it raises stops the run and propagates out of
``compute_offset``: that is how a host cancels.
"""

from __future__ import annotations

import sys
import time

STAGES = ("input", "signed_distance", "medial_axis", "shape_diameter", "offset_field",
          "isosurface", "postprocess", "inner_offset")


def report(progress, stage: str, fraction: float) -> None:
    """Call ``progress(stage, fraction)`` if a callback was given."""
    if progress is not None:
        progress(stage, min(max(float(fraction), 0.0), 1.0))


class TerminalProgress:
    """A one-line progress bar per stage on a terminal stream (the command line's).

    Parameters
    ----------
    stream : text stream
        Usually ``sys.stderr``.
    width : int
        Characters of the bar.
    """

    def __init__(self, stream=None, width: int = 30):
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.stage = None
        self.started = time.perf_counter()

    def __call__(self, stage: str, fraction: float) -> None:
        if stage != self.stage:
            if self.stage is not None:
                self._draw(self.stage, 1.0, done=True)
            self.stage = stage
            self.started = time.perf_counter()
        self._draw(stage, fraction, done=False)

    def close(self) -> None:
        """Finish the current line."""
        if self.stage is not None:
            self._draw(self.stage, 1.0, done=True)
            self.stage = None

    def _draw(self, stage, fraction, done):
        filled = int(round(fraction * self.width))
        bar = "#" * filled + "-" * (self.width - filled)
        elapsed = time.perf_counter() - self.started
        line = f"\r{stage:<16} [{bar}] {100 * fraction:5.1f}% {elapsed:6.1f} s"
        self.stream.write(line + ("\n" if done else ""))
        self.stream.flush()
