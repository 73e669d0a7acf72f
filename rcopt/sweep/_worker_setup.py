"""Set-up of each local Dask worker process of a study (a Dask preload module).

A ``LocalCluster``'s worker processes share the terminal's process group with ``rcopt sweep``:
Ctrl-C reaches them too, and each would end with a page of asyncio tracebacks before the
study's own one line "interrupted". The study, in the parent process, handles the interrupt
(it cancels the tasks, writes the folder's state and closes the cluster, which stops its
workers); so each worker starts with SIGINT blocked (inherited from the study's start of
the cluster, ``rcopt.sweep._study._sigint_held``) and ignores it from its set-up on
(restarted workers too).

Examples
--------
>>> import signal
>>> before = signal.getsignal(signal.SIGINT)
>>> dask_setup()
>>> signal.getsignal(signal.SIGINT) == signal.SIG_IGN
True
>>> _ = signal.signal(signal.SIGINT, before)
"""

from __future__ import annotations

import signal
import threading
from typing import Any

__all__ = ["dask_setup"]


def dask_setup(worker: Any = None) -> None:
    """Ignore SIGINT in this worker process (Dask calls this when the worker starts).

    Parameters
    ----------
    worker : distributed.Worker, optional
        The worker being started (unused).
    """
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
