"""What the command line shows on stderr: a one-line progress bar and log records, never on one line.

The bar redraws its line with a carriage return and no newline; a log record written while the
bar's line is open would continue it (``[###---] 92.0% physics check INFO ...``). Both write
through one :class:`StderrLine`, which ends the bar's line before a record goes out; the bar
starts a fresh line at its next update.
"""

from __future__ import annotations

import logging
import sys
import time

LOG_FORMAT = "%(levelname)s %(name)s: %(message)s"


class StderrLine:
    """Tracks whether stderr's cursor stands after an unfinished progress-bar line."""

    def __init__(self) -> None:
        self.open = False

    def draw(self, text: str) -> None:
        """Overwrite the current line with ``text`` (no newline: the line stays open)."""
        sys.stderr.write(f"\r{text}")
        sys.stderr.flush()
        self.open = True

    def end(self) -> None:
        """Finish an open line with a newline, so that the next write starts a line of its own."""
        if self.open:
            sys.stderr.write("\n")
            sys.stderr.flush()
            self.open = False


#: The process's one stderr line, shared by the progress bar and the log handler.
STDERR_LINE = StderrLine()


class ProgressBar:
    """A one-line text progress bar on stderr for the library's ``progress(stage, fraction)``.

    ``fraction`` is in [0, 1] (clipped); the line shows the bar, the percentage, the seconds since
    the bar was made and the stage's name (40 characters at most). At 1.0 the line is ended.
    """

    def __init__(self, width: int = 30, line: StderrLine = STDERR_LINE) -> None:
        self.width = width
        self.line = line
        self.t0 = time.perf_counter()

    def __call__(self, stage: str, fraction: float) -> None:
        fraction = max(0.0, min(1.0, fraction))
        done = int(self.width * fraction)
        bar = "#" * done + "-" * (self.width - done)
        elapsed = time.perf_counter() - self.t0
        self.line.draw(f"[{bar}] {100 * fraction:5.1f}% {elapsed:6.1f}s {stage[:40]:<40}")
        if fraction >= 1.0:
            self.line.end()


class BarAwareHandler(logging.StreamHandler):
    """A stderr log handler that ends an open progress-bar line before each record."""

    def __init__(self, line: StderrLine = STDERR_LINE) -> None:
        super().__init__()  # stream: sys.stderr at construction; see emit for later swaps
        self.line = line

    def emit(self, record: logging.LogRecord) -> None:
        self.setStream(sys.stderr)  # the stream of the moment (tests and callers swap it)
        self.line.end()
        super().emit(record)


def configure_logging(verbose: bool = False) -> None:
    """Root logging for a command: INFO (DEBUG if ``verbose``) through :class:`BarAwareHandler`.

    Like :func:`logging.basicConfig`, a no-op when the root logger has handlers already.
    """
    handler = BarAwareHandler()
    handler.setFormatter(logging.Formatter(LOG_FORMAT))
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO, handlers=[handler])
