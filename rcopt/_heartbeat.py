"""A progress line on stderr every few seconds while long native work runs.

Native solvers (IPOPT through CasADi, Clarabel through cvxpy) release Python's lock while they
work, so a daemon thread can tell the user the command is still alive::

    [reference quintic] ... IPOPT still running after 10 s (optimized placement, limit round 1)
    rcopt verify: ... still certifying after 30 s (every plant of [uncertainty])

Nothing is printed when the work ends before the first interval (a short run).
"""

from __future__ import annotations

import sys
import threading
import time

__all__ = ["Heartbeat", "MIN_INTERVAL_S"]

#: The shortest pause between two lines (an interval of 0 prints at once, then so).
MIN_INTERVAL_S = 0.5


class Heartbeat:
    """While the ``with`` block runs, the line ``f"{prefix} after {elapsed:.0f} s{suffix}"`` on
    stderr every ``interval_s`` seconds, from a daemon thread.

    Parameters
    ----------
    prefix, suffix : str
        The line's text before and after the elapsed time.
    interval_s : float or None
        Seconds between two lines; None: silent; 0: a line at once, then every
        :data:`MIN_INTERVAL_S`.
    name : str
        The thread's name.

    Examples
    --------
    >>> import contextlib, io, time
    >>> err = io.StringIO()
    >>> with contextlib.redirect_stderr(err), Heartbeat("solving", " (an example)", 0.0):
    ...     time.sleep(0.2)
    >>> err.getvalue().splitlines()[0]
    'solving after 0 s (an example)'
    >>> with Heartbeat("silent", "", None):  # None: no thread, no line
    ...     pass
    """

    def __init__(self, prefix: str, suffix: str, interval_s: float | None, *,
                 name: str = "rcopt-heartbeat") -> None:
        self.prefix, self.suffix, self.interval_s, self.name = prefix, suffix, interval_s, name
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = 0.0

    def __enter__(self) -> Heartbeat:
        if self.interval_s is not None:
            self._t0 = time.perf_counter()
            self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
            self._thread.start()
        return self

    def _run(self) -> None:
        assert self.interval_s is not None
        wait = max(self.interval_s, 0.0)
        while not self._stop.wait(wait):
            elapsed = time.perf_counter() - self._t0
            print(f"{self.prefix} after {elapsed:.0f} s{self.suffix}", file=sys.stderr,
                  flush=True)
            wait = max(self.interval_s, MIN_INTERVAL_S)

    def __exit__(self, *exc: object) -> None:
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
