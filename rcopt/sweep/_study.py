"""The study: quasi-random samples of the set on Dask, then a worst-case search.

The engine is :mod:`dask.distributed`: without a scheduler address a ``LocalCluster`` with one
worker process per core (one thread each: a rollout holds the GIL-free C call, but the learning
update between trials is numpy and Python), with one the given scheduler. Samples go in batches
(several per task) so the scheduler's cost per task stays a small fraction of the rollouts'; a
task whose worker dies is retried on another (``retries``).

Examples
--------
>>> from rcopt.problem import load_problem, problems_dir
>>> spec = load_problem(problems_dir() / "painting_sweep.toml")
>>> study_key(spec, 80, "auto") == study_key(spec, 80, "auto") != study_key(spec, 40, "auto")
True
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from rcopt import _interrupt
from rcopt._validation import check_choice, check_scalar
from rcopt.errors import InputError, RcoptError
from rcopt.problem import ProblemSpec
from rcopt.sweep._evaluate import StudyTask, evaluate_batch, summarise_rms
from rcopt.sweep._space import Dimension, dimensions, require_set, to_values, unit_samples
from rcopt.sweep._store import StudyFolder, require_engine

__all__ = ["SweepSettings", "SweepResult", "SampleResult", "run_sweep", "study_key"]


@dataclass(frozen=True, kw_only=True)
class SweepSettings:
    """Settings of a study (the CLI's options)."""

    samples: int
    """Number N of quasi-random samples of the set."""
    iterations: int | None = None
    """Trials per sample; default ``[ilc].iterations``."""
    workers: int | None = None
    """Local worker processes; default one per core (ignored with ``scheduler``)."""
    scheduler: str | None = None
    """Address of a running Dask scheduler (``tcp://host:8786``); default a LocalCluster."""
    batch_size: int | None = None
    """Samples per task; default ``ceil(N / (8 workers))`` capped at 8 (the last tasks leave at
    most one batch's time idle)."""
    retries: int = 3
    """Times a task is retried on another worker when its worker dies."""
    worst_starts: int = 1
    """Worst samples the worst-case search starts from (0: no search)."""
    search_rounds: int = 3
    """Rounds of the pattern search from each start (each evaluates 2 d neighbours)."""
    search_step: float = 0.25
    """First step of the pattern search, a fraction of each range (halved when no neighbour is
    worse)."""
    backend: str = "auto"
    """Rollout backend (:data:`rcopt.simulation.BACKENDS`)."""
    progress: bool = True
    """Progress (samples done, rate, time left) on stderr."""


@dataclass(frozen=True, kw_only=True)
class SampleResult:
    """One evaluated member of the set."""

    id: int | str
    """Sample index (from 0), or the search point's key."""
    values: dict[str, float]
    """The sampled coordinates, by :attr:`Dimension.name`."""
    rms_rad: tuple[float, ...]
    """RMS tracking error of each trial run, rad."""
    diverged_at: int
    """Trial at which the divergence guard stopped the run (0: it did not)."""
    first_rms_rad: float
    final_rms_rad: float
    diverged: bool
    converged: bool
    score: float
    """Last trial's RMS error, inf if diverged (the worst-case search maximises it)."""


@dataclass(frozen=True, kw_only=True)
class SweepResult:
    """The outcome of :func:`run_sweep` (the folder holds the same, on disk)."""

    spec: ProblemSpec = field(repr=False)
    dims: tuple[Dimension, ...]
    fixed: dict[str, float]
    samples: tuple[SampleResult, ...]
    search: tuple[SampleResult, ...]
    n_trials: int
    out: Path
    engine: dict[str, Any]
    """Workers, batch size, tasks, timings and the measured scheduling overhead."""
    computed: int
    """Samples computed by this run (the rest were in the folder already)."""
    search_computed: int = 0
    """Search points computed by this run (the rest were in the folder already)."""


def study_key(spec: ProblemSpec, iterations: int, backend: str) -> str:
    """Content hash of a study's problem, trials and backend (hex)."""
    content = {k: v for k, v in asdict(spec).items() if k != "source"}  # not where it lives
    doc = json.dumps(
        {"spec": content, "iterations": iterations, "backend": backend},
        sort_keys=True, default=str,
    )
    return hashlib.sha256(doc.encode()).hexdigest()


class _Progress:
    """Samples done, rate and time left, on stderr (a line every few seconds off a terminal)."""

    def __init__(self, total: int, done: int, enabled: bool, what: str = "samples") -> None:
        self.total, self.start_done, self.done = total, done, done
        self.enabled = enabled
        self.tty = hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
        self.t0 = time.perf_counter()
        self.last = 0.0
        self.what = what

    def update(self, done: int) -> None:
        self.done = done
        now = time.perf_counter()
        if not self.enabled or (now - self.last < (0.5 if self.tty else 5.0) and done < self.total):
            return
        self.last = now
        rate = (done - self.start_done) / max(now - self.t0, 1e-9)
        left = (self.total - done) / rate if rate > 0 else float("nan")
        eta = "?" if not math.isfinite(left) else f"{left:.0f} s"
        line = f"sweep: {done}/{self.total} {self.what}, {rate:.3g}/s, about {eta} left"
        sys.stderr.write(("\r" + line + "   ") if self.tty else line + "\n")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            sys.stderr.write("\n")
            sys.stderr.flush()


#: Seconds the probe of a ``--scheduler`` address waits for a TCP connection (Dask's own
#: connect waits 30 s before it gives up on an address where nothing listens).
SCHEDULER_PROBE_S = 3.0

#: Dask protocols whose address is ``host:port`` over TCP (probed before the study starts).
_TCP_PROTOCOLS = ("tcp", "tls", "ws", "wss")


def _probe_scheduler(address: str, timeout_s: float = SCHEDULER_PROBE_S) -> None:
    """Refuse at once a scheduler address where nothing listens (one short TCP connect).

    Parameters
    ----------
    address : str
        ``tcp://host:port`` (or ``host:port``; ``tls://``, ``ws://``, ``wss://`` too). Other
        protocols (``inproc://``, ``ucx://``) are left to Dask.
    timeout_s : float
        Seconds to wait for the connection.

    Raises
    ------
    InputError
        The address has no port, its host does not resolve, or nothing accepts a connection
        there within ``timeout_s``.
    """
    import socket

    from distributed.comm.addressing import parse_address, parse_host_port

    expected = ("expected the address of a running Dask scheduler, as `dask scheduler` prints "
                "it (tcp://host:8786)")
    try:
        protocol, location = parse_address(address)
        if protocol not in _TCP_PROTOCOLS:
            return
        host, port = parse_host_port(location)
    except ValueError as err:
        raise InputError(f"--scheduler {address}: {err}; {expected}.") from err
    where = f"[{host}]:{port}" if ":" in host else f"{host}:{port}"  # an IPv6 host in []
    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s):
            pass
    except TimeoutError as err:
        raise InputError(f"--scheduler {address}: no answer from {where} within "
                         f"{timeout_s:g} s; {expected}.") from err
    except socket.gaierror as err:
        raise InputError(f"--scheduler {address}: host {host!r} does not resolve "
                         f"({err.strerror}); {expected}.") from err
    except OSError as err:
        reason = err.strerror or type(err).__name__
        raise InputError(f"--scheduler {address}: nothing listens at {where} "
                         f"({reason}); {expected}.") from err


def _client(settings: SweepSettings) -> tuple[Any, Any, int]:
    """(client, cluster or None, workers)."""
    from dask.distributed import Client, LocalCluster

    if settings.scheduler is not None:
        try:
            client = Client(settings.scheduler, timeout=30)
        except (OSError, TimeoutError) as err:
            raise RcoptError(
                f"--scheduler {settings.scheduler}: no Dask scheduler answered ({err}); expected "
                "the address of a running `dask scheduler` (tcp://host:8786)."
            ) from err
        n = max(1, len(client.nthreads()))
        return client, None, n
    n = settings.workers or os.cpu_count() or 1
    # Ctrl-C reaches the workers too (one process group): the study handles it (it cancels the
    # tasks, writes the folder's state and closes the cluster), the workers ignore it. They are
    # started with SIGINT blocked (_sigint_held), which a process keeps across its exec, so
    # none prints a traceback half-way through its start-up; each then ignores it
    # (_worker_setup, a restarted worker too). A Ctrl-C during the cluster's start (a few
    # seconds) waits in the study's process until the start is done, then stops the study.
    started: list[Any] = []  # closed again if the start is interrupted
    try:
        with _sigint_held():
            started.append(LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                # no dashboard, and the scheduler's HTTP server (always started) on a free
                # port: on its default, 8787, a second cluster on the machine (another study)
                # printed a four-line "Port 8787 is already in use" UserWarning
                scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
                silence_logs=40,  # logging.ERROR: a killed worker is reported by the study
                preload=["rcopt.sweep._worker_setup"],
            ))
            started.append(Client(started[0]))
    except BaseException:
        with _sigint_held():
            _close(*reversed(started))
        raise
    return started[1], started[0], n


@contextlib.contextmanager
def _sigint_held() -> Any:
    """Hold a SIGINT (Ctrl-C) back inside the block and deliver it at its end.

    In the main thread SIGINT is blocked (``pthread_sigmask``): processes started inside the
    block, and threads (Dask's event loop, which starts the workers and restarts them), keep
    it blocked, so a Ctrl-C never reaches them; one that reaches a thread started before is
    recorded by a handler of the block's own. At the block's end the handler of before is back
    and a Ctrl-C of the block is raised to it (:func:`signal.raise_signal`: rcopt's
    :class:`rcopt._interrupt.Interrupted`, Python's ``KeyboardInterrupt``). Ignoring SIGINT
    instead (``SIG_IGN``) would lose that Ctrl-C: the user would have to press again. With
    rcopt's handlers (:func:`rcopt._interrupt.install`) a SIGTERM is held back too
    (:func:`rcopt._interrupt.deferred`). Where there are no signal masks (Windows) SIGINT
    is ignored inside the block, as before.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    masks = hasattr(signal, "pthread_sigmask")
    held: list[int] = []
    previous = signal.signal(signal.SIGINT,
                             (lambda signum, frame: held.append(signum)) if masks
                             else signal.SIG_IGN)
    if masks:
        # multiprocessing's resource tracker, started by the first process a thread spawns,
        # unblocks SIGINT in that thread once it runs (CPython's resource_tracker): started
        # here first, it leaves the mask of Dask's process-starting threads alone
        from multiprocessing import resource_tracker

        resource_tracker.ensure_running()
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    with _interrupt.deferred():  # rcopt's: a SIGTERM (and the Ctrl-C) raised after the block
        try:
            yield
        finally:
            if masks:  # a Ctrl-C of the block is delivered here, to the block's handler
                signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
            signal.signal(signal.SIGINT, signal.SIG_DFL if previous is None else previous)
            if held:
                signal.raise_signal(signal.SIGINT)  # to the handler of before


def _close(*closable: Any) -> None:
    """Close each of the Dask objects of a start that failed (client, cluster); one that
    fails to close is left: the start's own error is what is raised."""
    for c in closable:
        with contextlib.suppress(Exception):
            c.close()


def _to_result(row: dict[str, Any], names: Sequence[str], n_trials: int) -> SampleResult:
    rms = tuple(float(r) for r in row["rms_rad"])
    s = summarise_rms(rms, int(row["diverged_at"]), n_trials)
    return SampleResult(
        id=row["id"], values={k: float(row[k]) for k in names}, rms_rad=rms,
        diverged_at=int(row["diverged_at"]), **s,
    )


class _Runner:
    """Submits batches, streams their rows into the folder, tracks timings.

    The Dask client comes from ``connect`` (client, workers), called the first time a batch is
    to run: a study whose samples and search points are all in the folder starts no cluster.
    """

    def __init__(self, connect: Callable[[], tuple[Any, int]], task: StudyTask,
                 folder: StudyFolder, retries: int) -> None:
        self.task, self.folder, self.retries = task, folder, retries
        self._connect = connect
        self._client: Any = None
        self._n_workers = 0
        self.compute_s = 0.0
        self.tasks = 0
        self.rows_run: dict[str, int] = {"samples": 0, "search": 0}  # computed, by kind
        self.workers_seen: set[str] = set()
        self.spans: dict[str, list[tuple[float, float]]] = {}

    @property
    def connected(self) -> bool:
        """Whether the client was asked for (a cluster started or a scheduler reached)."""
        return self._client is not None

    @property
    def client(self) -> Any:
        """The Dask client (connected on first use)."""
        if self._client is None:
            self._client, self._n_workers = self._connect()
        return self._client

    @property
    def n_workers(self) -> int:
        """The cluster's workers (connected on first use)."""
        _ = self.client
        return self._n_workers

    def gaps_s(self) -> float:
        """Time each worker spent between its tasks (from its first start to its last stop,
        minus the tasks): the scheduler's cost per task, seen from the workers."""
        total = 0.0
        for spans in self.spans.values():
            spans = sorted(spans)
            total += sum(max(0.0, b[0] - a[1]) for a, b in itertools.pairwise(spans))
        return total

    def run(
        self, kind: str, items: Sequence[tuple[Any, dict[str, float]]], batch: int,
        extra: Callable[[Any], dict[str, Any]], on_done: Callable[[int], None],
    ) -> list[dict[str, Any]]:
        if not items:
            return []
        from dask.distributed import as_completed

        batches = [items[k : k + batch] for k in range(0, len(items), batch)]
        futures = [
            self.client.submit(
                evaluate_batch, self.task, [(sid if isinstance(sid, int) else k, v)
                                            for k, (sid, v) in enumerate(b)],
                retries=self.retries, pure=False,
            )
            for b in batches
        ]
        index = {f.key: b for f, b in zip(futures, batches, strict=True)}
        rows: list[dict[str, Any]] = []
        done = 0
        try:
            for fut in as_completed(futures):
                out = fut.result()
                b = index[fut.key]
                part = []
                for (sid, values), r in zip(b, out["rows"], strict=True):
                    row = {"id": sid, **values, **extra(sid),
                           "rms_rad": r["rms_rad"], "diverged_at": r["diverged_at"],
                           "wall_s": r["wall_s"], "worker": out["worker"]}
                    part.append(row)
                self.folder.append(kind, part)
                rows.extend(part)
                self.rows_run[kind] += len(part)
                self.compute_s += out["compute_s"]
                self.tasks += 1
                self.workers_seen.add(out["worker"])
                self.spans.setdefault(out["worker"], []).append((out["start"], out["stop"]))
                done += len(part)
                on_done(done)
        except BaseException:
            for f in futures:
                f.cancel()
            raise
        return rows


def _point_key(u: np.ndarray) -> str:
    return hashlib.sha1(np.round(np.asarray(u, dtype=float), 12).tobytes()).hexdigest()[:16]


def run_sweep(spec: ProblemSpec, out: str | Path, settings: SweepSettings, *,
              force: bool = False, client: Any | None = None) -> SweepResult:
    """Sample the set of ``[uncertainty]``, run every sample's trials on Dask, search the worst.

    Parameters
    ----------
    spec : ProblemSpec
        A problem with ``[uncertainty]`` (docs/problem-format.md).
    out : str or pathlib.Path
        The study folder (docs/sweep.md). If it holds the same study, only the missing samples
        (and search points) are computed; with nothing missing no cluster is started.
    settings : SweepSettings
    force : bool
        Discard an earlier study in ``out``.
    client : dask.distributed.Client, optional
        Use this client (and its cluster) instead of the one ``settings`` describe; it is left
        open.

    Returns
    -------
    SweepResult

    Raises
    ------
    InputError
        Without ``[uncertainty]`` (before any work), for a bad setting, or a
        ``settings.scheduler`` where nothing accepts a connection (a probe of a few seconds,
        before the folder is touched).
    OutputExistsError
        ``out`` holds something else, or another study (without ``force``).

    Notes
    -----
    Sample k is point k of the scrambled Sobol sequence seeded by ``[uncertainty].seed``, mapped
    onto the ranges (:func:`rcopt.sweep._space.to_values`); the same seed gives the same plants.
    The worst-case search is a pattern (compass) search on the unit cube of the ranges from the
    ``worst_starts`` worst samples: each round evaluates the 2 d neighbours at the current step
    (clipped to the box) in parallel and moves to the worst one if it is worse than the centre,
    else halves the step. It maximises the last trial's RMS error; a diverged point is worst.
    """
    u_set = require_set(spec)
    dims, fixed = dimensions(spec)
    require_engine()
    n = int(check_scalar("samples", settings.samples, integer=True, positive=True))
    n_trials = spec.ilc.iterations if settings.iterations is None else int(
        check_scalar("iterations", settings.iterations, integer=True, positive=True))
    check_choice("backend", settings.backend, ("auto", "compiled", "vm"))
    check_scalar("worst_starts", settings.worst_starts, integer=True, nonnegative=True)
    check_scalar("search_rounds", settings.search_rounds, integer=True, nonnegative=True)
    if settings.scheduler is not None and client is None:  # in seconds, before the folder
        _probe_scheduler(settings.scheduler)
    key = study_key(spec, n_trials, settings.backend)
    identity = {
        "study": key, "task": spec.task.name, "seed": u_set.seed,
        "distribution": u_set.distribution, "trials": n_trials,
        "dimensions": [[d.name, d.low, d.high] for d in dims],
    }
    folder = StudyFolder(out, identity, force=force)
    names = [d.name for d in dims]
    unit = unit_samples(len(dims), n, u_set.seed)
    vals = to_values(unit, dims, distribution=u_set.distribution, sigmas=u_set.normal_sigmas)
    have = {r["id"]: r for r in folder.rows("samples")}
    missing = [k for k in range(n) if k not in have]
    started = datetime.now(UTC).isoformat(timespec="seconds")
    task = StudyTask(key=key, spec=spec, iterations=n_trials, backend=settings.backend)
    engine: dict[str, Any] = {}
    search_rows: list[dict[str, Any]] = []
    cluster = own = None
    status = "interrupted"

    def connect() -> tuple[Any, int]:
        """The client (started now unless given) and its workers; the engine's first keys."""
        nonlocal cluster, own
        t0 = time.perf_counter()
        if client is not None:
            c, n_workers = client, max(1, len(client.nthreads()))
        else:
            if settings.progress:  # the cluster's start takes seconds to tens of seconds
                where = settings.scheduler or "a local Dask cluster"
                todo = (f"{len(missing)} of {n} samples to run ({len(have)} "
                        f"already in {folder.path})" if phase == "samples"
                        else f"all {n} samples in {folder.path}; the worst-case search has "
                        "points to run")
                sys.stderr.write(f"sweep: {todo}; starting {where} ...\n")
                sys.stderr.flush()
            c, cluster, n_workers = _client(settings)
            own = c
        engine["startup_s"] = time.perf_counter() - t0
        engine["workers"] = n_workers
        engine["scheduler"] = settings.scheduler or "LocalCluster (processes)"
        return c, n_workers

    phase = "samples"  # then "search" (what the cluster's start line says it is for)
    try:  # from the "running" state on, an interrupt leaves "interrupted"
        folder.write_state("running", samples=n, started=started, done=len(have) if n else 0)
        load_start = os.getloadavg()[0]
        runner = _Runner(connect, task, folder, settings.retries)
        new: list[dict[str, Any]] = []
        if missing:
            batch = settings.batch_size or max(
                1, min(8, math.ceil(len(missing) / (8 * runner.n_workers))))
            engine["batch_size"] = batch
            bar = _Progress(n, len(have), settings.progress)
            items = [(k, {**fixed, **dict(zip(names, vals[k].tolist(), strict=True))})
                     for k in missing]
            t_phase = time.perf_counter()
            try:
                new = runner.run("samples", items, batch, lambda sid: {},
                                 lambda d: bar.update(len(have) + d))
            finally:
                bar.close()
            phase_s = time.perf_counter() - t_phase
            engine.update(
                sampling_wall_s=phase_s, tasks=runner.tasks, task_compute_s=runner.compute_s,
                workers_seen=len(runner.workers_seen),
            )
            for r in new:
                have[r["id"]] = r
            # what the workers did not spend computing: scheduling, transfer, idle at the end
            engine["overhead_fraction"] = max(
                0.0, 1.0 - runner.compute_s / (runner.n_workers * phase_s))
            # of which the gaps between consecutive tasks on a worker, against the computing
            engine["scheduling_gap_fraction"] = runner.gaps_s() / max(runner.compute_s, 1e-12)
            engine["samples_per_s"] = len(new) / phase_s
        phase = "search"
        samples = [_to_result(have[k], names, n_trials) for k in range(n)]
        t_search = time.perf_counter()
        search_rows = _search(samples, dims, fixed, unit, folder, runner, settings, u_set)
        engine["search_evaluations"] = len(search_rows)
        engine["search_wall_s"] = time.perf_counter() - t_search
        if not runner.connected:
            engine["scheduler"] = "none: every sample and search point was in the folder"
            if settings.progress:
                search_part = (f" and the worst-case search's {len(search_rows)} points"
                               if search_rows else "")
                sys.stderr.write(f"sweep: all {n} samples{search_part} already in "
                                 f"{folder.path}; nothing to compute, no cluster started\n")
                sys.stderr.flush()
        # the machine's 1-minute load average at the start and the end of this run (a shared
        # machine's rates carry its load)
        engine["load_1min"] = [load_start, os.getloadavg()[0]]
        status = "complete"
    except KeyboardInterrupt:
        status = "interrupted"
        raise
    except BaseException:
        status = "failed"
        raise
    finally:
        # a Ctrl-C while the cluster closes waits until the folder's state is written
        with _sigint_held():
            if own is not None:
                own.close()
            if cluster is not None:
                cluster.close()
            folder.write_state(
                status, samples=n, started=started,
                finished=datetime.now(UTC).isoformat(timespec="seconds"),
                done=len(have), engine=engine,
            )
    search = [_to_result(r, names, n_trials) for r in search_rows]
    return SweepResult(
        spec=spec, dims=dims, fixed=fixed, samples=tuple(samples), search=tuple(search),
        n_trials=n_trials, out=folder.path, engine=engine, computed=len(missing),
        search_computed=runner.rows_run["search"],
    )


def _search(
    samples: Sequence[SampleResult], dims: tuple[Dimension, ...], fixed: dict[str, float],
    unit: np.ndarray, folder: StudyFolder, runner: _Runner, settings: SweepSettings, u_set: Any,
) -> list[dict[str, Any]]:
    """Pattern search for the worst last-trial RMS, from the worst samples (see run_sweep)."""
    if settings.worst_starts == 0 or settings.search_rounds == 0:
        return []
    have = {r["id"]: r for r in folder.rows("search")}
    used: list[dict[str, Any]] = []
    n_trials = runner.task.iterations
    names = [d.name for d in dims]
    # at most 2 d new points a round from each start (fewer: cached, clipped or stopped early)
    bar = _Progress(settings.worst_starts * settings.search_rounds * 2 * len(dims), 0,
                    settings.progress, what="search evaluations (at most)")
    counted = [0]

    def values_of(u: np.ndarray) -> dict[str, float]:
        v = to_values(u, dims, distribution=u_set.distribution, sigmas=u_set.normal_sigmas)[0]
        return {**fixed, **dict(zip(names, v.tolist(), strict=True))}

    def evaluate(points: Iterable[np.ndarray]) -> list[SampleResult]:
        pts = list(points)
        keys = [_point_key(u) for u in pts]
        todo = [(k, values_of(u)) for k, u in zip(keys, pts, strict=True) if k not in have]
        todo = list({k: v for k, v in todo}.items())
        if todo:
            units = {k: u for k, u in zip(keys, pts, strict=True)}
            rows = runner.run(
                "search", todo, max(1, math.ceil(len(todo) / runner.n_workers)),
                lambda sid: {f"u_{j}": float(units[sid][j]) for j in range(len(dims))},
                lambda d: bar.update(counted[0] + d),
            )
            counted[0] += len(rows)
            for r in rows:
                have[r["id"]] = r
        out = []
        for k in keys:
            used.append(have[k])
            out.append(_to_result(have[k], names, n_trials))
        return out

    ranked = sorted(range(len(samples)), key=lambda k: (-samples[k].score, k))
    starts = [k for k in ranked if not samples[k].diverged][: settings.worst_starts]
    try:
        _pattern_search(starts, samples, unit, settings, len(dims), evaluate)
    finally:
        if counted[0]:
            bar.close()
    # one row per point, in the order first used
    seen: dict[Any, dict[str, Any]] = {}
    for r in used:
        seen.setdefault(r["id"], r)
    return list(seen.values())


def _pattern_search(
    starts: Sequence[int], samples: Sequence[SampleResult], unit: np.ndarray,
    settings: SweepSettings, d: int, evaluate: Callable[[Iterable[np.ndarray]], list[SampleResult]],
) -> None:
    """The compass search's rounds from each start (see run_sweep); ``evaluate`` records."""
    for k in starts:
        centre, best = unit[k].copy(), samples[k].score
        step = settings.search_step
        for _ in range(settings.search_rounds):
            nbrs = []
            for j in range(d):
                for sgn in (1.0, -1.0):
                    p = centre.copy()
                    p[j] = min(max(p[j] + sgn * step, 0.0), 1.0 - 1e-12)
                    nbrs.append(p)
            res = evaluate(nbrs)
            j_best = max(range(len(res)), key=lambda i: res[i].score)
            if res[j_best].score > best:
                centre, best = nbrs[j_best], res[j_best].score
                if not math.isfinite(best):
                    break  # a divergent plant: nothing is worse
            else:
                step *= 0.5
