"""The verification folder's figure, the ILC condition, and the process that draws it.

:func:`draw_ilc_condition` draws ``|Q| |1 - e^{jw Delta} H|`` against frequency with the bound
1 as PNG bytes (matplotlib's Agg canvas); :func:`rcopt.certificate.plot_ilc_condition` draws
it from an :class:`~rcopt.ilc_convergence.IlcAnalysis`.

:func:`start_figure_worker` starts a Python process that imports matplotlib (about 0.3 s of
CPU on a quiet machine, 1 s under load) while ``rcopt verify`` imports numpy, scipy and
Clarabel and loads the problem, which is one core's work: on a machine with two cores the
figure's imports and drawing then run beside the certificate instead of inside its process,
where they held the GIL that the LMIs' threads need between Clarabel solves
(:func:`rcopt.certificate.certify_problem`, ``figure=``). The process gets the curves and
returns the PNG of the same function, so the file is the same bytes as drawn in process
(``tests/test_verify_figure.py``). The process is started only when a core is free (on a busy
machine it would add its interpreter and numpy's import to the run's CPU time and gain
nothing). This module imports only the standard library at the top.
"""

from __future__ import annotations

import io
import math
import os
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

#: Seconds :meth:`FigureWorker.result` waits for the process's PNG before it gives up (the
#: caller then draws the figure in its own process; the process is ended).
WORKER_TIMEOUT_S = 120.0

#: ``10^k`` tick labels in plain text (superscript digits), instead of mathtext.
_SUPERSCRIPT = str.maketrans("-0123456789", "\u207b\u2070\u00b9\u00b2\u00b3\u2074\u2075"
                                            "\u2076\u2077\u2078\u2079")


def draw_ilc_condition(
    omega_rad_s: Any,
    condition: Any,
    *,
    Delta_s: float,
    q_filter_cutoff_hz: float | None,
    analysed: bool = True,
) -> bytes:
    r"""The figure of ``|Q| |1 - e^{jw Delta} H|`` against frequency with the bound 1, as PNG.

    Parameters
    ----------
    omega_rad_s : array_like, shape (F,)
        Frequencies, rad/s (those <= 0 are left out of the log axis).
    condition : array_like, shape (n_joints, F)
        ``|Q(e^{jwh})| |1 - e^{jw Delta} H(e^{jwh})|`` per joint (one curve each).
    Delta_s : float
        The ILC time shift, s (in the title).
    q_filter_cutoff_hz : float or None
        The Q-filter's cut-off, Hz (in the title; None: no Q-filter).
    analysed : bool
        False: a figure that says "ILC not analysed".

    Returns
    -------
    bytes
        The PNG file (700 x 400 pixels).

    Notes
    -----
    Plain-text labels (Unicode omega, Delta, minus and superscript digits) and fixed decade
    ticks instead of matplotlib's mathtext and log locator and formatter, and the legend at a
    fixed place instead of ``loc="best"``: the same figure, drawn in a third of the time (the
    mathtext parser alone took 0.1-0.3 s).

    Examples
    --------
    >>> import numpy as np
    >>> w = np.geomspace(0.1, 3000.0, 50)
    >>> png = draw_ilc_condition(w, [w / (1 + w)], Delta_s=1e-3, q_filter_cutoff_hz=None)
    >>> png[:8] == b"\x89PNG\r\n\x1a\n"
    True
    """
    import numpy as np

    # The Agg canvas directly, without pyplot: no global state, no GUI backend, faster import.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import FixedFormatter, FixedLocator, NullFormatter

    fig = Figure(figsize=(7.0, 4.0))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    fig.subplots_adjust(left=0.11, right=0.97, bottom=0.13, top=0.91)
    w = np.asarray(omega_rad_s, dtype=float)
    if analysed and w.size:
        keep = w > 0
        for j, row in enumerate(np.asarray(condition, dtype=float)):
            ax.plot(w[keep], row[keep], label=f"joint {j + 1}", lw=1.5,
                    ls="-" if j == 0 else "--")
        ax.set_xscale("log")
        ax.axhline(1.0, color="k", lw=1.0, label="bound 1")
        lo, hi = ax.get_xlim()
        decades = range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1)
        ax.xaxis.set_major_locator(FixedLocator([10.0**d for d in decades]))
        ax.xaxis.set_major_formatter(
            FixedFormatter(["10" + str(d).translate(_SUPERSCRIPT) for d in decades]))
        ax.xaxis.set_minor_locator(FixedLocator([k * 10.0**d for d in decades
                                                 for k in range(2, 10)]))
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlim(lo, hi)
        ax.set_xlabel("frequency \u03c9, rad/s")
        ax.set_ylabel("|Q| |1 \u2212 exp(j\u03c9\u0394) H(exp(j\u03c9h))|")
        q = "no Q-filter" if q_filter_cutoff_hz is None else f"Q at {q_filter_cutoff_hz:g} Hz"
        ax.set_title(f"ILC convergence condition (Delta = {Delta_s * 1e3:g} ms, {q})")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="lower right")
    else:
        ax.text(0.5, 0.5, "ILC not analysed", ha="center", va="center", transform=ax.transAxes)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


# ============================================================================================
# The process that draws it
# ============================================================================================


def _request(omega_rad_s: Any, condition: Any, *, Delta_s: float,
             q_filter_cutoff_hz: float | None, analysed: bool) -> bytes:
    """The arguments of :func:`draw_ilc_condition` as ``.npz`` bytes (float64, exact)."""
    import numpy as np

    buf = io.BytesIO()
    np.savez(buf, omega=np.asarray(omega_rad_s, dtype=float),
             condition=np.asarray(condition, dtype=float), Delta_s=np.float64(Delta_s),
             q_filter_cutoff_hz=np.float64(math.nan if q_filter_cutoff_hz is None
                                           else q_filter_cutoff_hz),
             analysed=np.bool_(analysed))
    return buf.getvalue()


class FigureWorker:
    """A process that draws one :func:`draw_ilc_condition` figure (:func:`start_figure_worker`).

    :meth:`submit` sends the curves (from a thread of its own: the pipe may be full while the
    process still imports matplotlib), :meth:`result` waits for the PNG; :meth:`close` ends
    the process if it was not used. ``None`` from :meth:`result` (the process failed, timed
    out or could not be started) means: draw it in this process.
    """

    def __init__(self, proc: subprocess.Popen[bytes]) -> None:
        self._proc = proc
        self._thread: threading.Thread | None = None
        self._png: bytes | None = None

    def submit(self, omega_rad_s: Any, condition: Any, *, Delta_s: float,
               q_filter_cutoff_hz: float | None, analysed: bool = True) -> None:
        """Send the arguments of :func:`draw_ilc_condition`; the process starts drawing."""
        if self._thread is not None:
            raise RuntimeError("FigureWorker.submit: the worker draws one figure only")
        data = _request(omega_rad_s, condition, Delta_s=Delta_s,
                        q_filter_cutoff_hz=q_filter_cutoff_hz, analysed=analysed)

        def talk() -> None:
            try:
                out, _ = self._proc.communicate(data, timeout=WORKER_TIMEOUT_S)
            except (OSError, ValueError, subprocess.SubprocessError):
                self.close()
                return
            if self._proc.returncode == 0 and out.startswith(b"\x89PNG\r\n\x1a\n"):
                self._png = out

        self._thread = threading.Thread(target=talk, name="rcopt-figure", daemon=True)
        self._thread.start()

    def result(self) -> bytes | None:
        """The PNG, or None (not submitted, or the process failed: draw it here)."""
        if self._thread is None:
            return None
        self._thread.join()
        return self._png

    def close(self) -> None:
        """End the process (if it still runs) and reap it."""
        if self._proc.poll() is None:
            self._proc.kill()
        try:
            self._proc.communicate(timeout=10)
        except (OSError, ValueError, subprocess.SubprocessError):
            pass


#: Environment variable: ``0`` never starts the figure's process, ``1`` always does; unset
#: (or anything else), it is started when a core is free (:func:`_a_core_is_free`).
FIGURE_PROCESS_ENV = "RCOPT_FIGURE_PROCESS"


def _a_core_is_free() -> bool:
    """Whether a core is free now, for the figure's process.

    On Linux the number of runnable tasks of ``/proc/loadavg`` (this process counted) is below
    the number of cores; elsewhere the 1-minute load average is below the cores less one (no
    load average: free). One core: never.
    """
    n = os.cpu_count() or 1
    if n < 2:
        return False
    try:
        runnable = int(Path("/proc/loadavg").read_text().split()[3].split("/")[0])
    except (OSError, ValueError, IndexError):
        try:
            return os.getloadavg()[0] < n - 1
        except (OSError, AttributeError):
            return True
    return runnable < n


def start_figure_worker() -> FigureWorker | None:
    """Start the process that imports matplotlib now and draws the figure it is sent.

    It runs the Python of this process with this package first on its path, ignores
    Ctrl-C (the command that started it says what happened, once), and exits when its input
    closes without a request. Returns None (the figure is then drawn in process) when the
    process cannot be started, or when no core is free (:func:`_a_core_is_free`): on a busy
    machine the process would only add its interpreter and numpy's import (about 0.2 s of
    CPU) to the run. ``$RCOPT_FIGURE_PROCESS`` (:data:`FIGURE_PROCESS_ENV`) = ``0`` never
    starts it, ``1`` always does.
    """
    choice = os.environ.get(FIGURE_PROCESS_ENV, "").strip()
    if choice == "0" or (choice != "1" and not _a_core_is_free()):
        return None
    root = str(Path(__file__).resolve().parents[1])
    code = (f"import sys; sys.path.insert(0, {root!r}); "
            "from rcopt._verify_figure import _main; _main()")
    try:
        proc = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    except OSError:
        return None
    return FigureWorker(proc)


def _main() -> None:
    """The worker process: import matplotlib, read one request from stdin, write the PNG."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import matplotlib.backends.backend_agg  # noqa: F401  (the point: import while waiting)
    import matplotlib.figure  # noqa: F401
    import matplotlib.ticker  # noqa: F401
    import numpy as np

    data = sys.stdin.buffer.read()
    if not data:  # the command did not need the figure
        return
    with np.load(io.BytesIO(data), allow_pickle=False) as req:
        cutoff = float(req["q_filter_cutoff_hz"])
        png = draw_ilc_condition(req["omega"], req["condition"], Delta_s=float(req["Delta_s"]),
                                 q_filter_cutoff_hz=None if math.isnan(cutoff) else cutoff,
                                 analysed=bool(req["analysed"]))
    sys.stdout.buffer.write(png)
    sys.stdout.buffer.flush()
