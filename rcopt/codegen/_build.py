"""Build, run and check the package's example with the C compiler (no make needed).

Examples
--------
A folder that holds no package fails to compile, as a :class:`~rcopt.errors.BuildError`:

>>> import tempfile
>>> from rcopt.codegen._build import build_example
>>> build_example(tempfile.mkdtemp())  # doctest: +ELLIPSIS
Traceback (most recent call last):
    ...
rcopt.errors.BuildError: ...
"""

from __future__ import annotations

import re
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rcopt._native import cached_executable, require_compiler
from rcopt._validation import check_scalar
from rcopt.codegen._package import CodegenPackage, CodegenResult
from rcopt.errors import BuildError, InputError

#: Flags the tests, ``rcopt codegen`` and the design's codegen stage compile the package with
#: (no warning allowed).
CODEGEN_CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")

#: Largest relative difference between the example's RMS errors and Python's for which
#: :func:`check_example`'s numbers count as agreeing (the loops are the same arithmetic; what
#: is left is the compiler's rounding).
CHECK_RTOL = 1e-9

_SOURCES = (
    "main.c", "rcopt_controller.c", "rcopt_controller_casadi.c", "rcopt_controller_data.c",
    "rcopt_plant.c", "rcopt_plant_casadi.c", "rcopt_plant_data.c",
)


def build_example(
    package_dir: str | Path,
    build_dir: str | Path | None = None,
    *,
    cflags: tuple[str, ...] = CODEGEN_CFLAGS,
) -> Path:
    """Compile the package's example with the C compiler (one compiler call, no make needed).

    Parameters
    ----------
    package_dir : str or pathlib.Path
        A folder written by :func:`rcopt.codegen.write_package`.
    build_dir : str or pathlib.Path, optional
        Where the executable goes (default: ``package_dir``).
    cflags : tuple of str
        Compiler flags (default :data:`CODEGEN_CFLAGS`, warnings are errors).

    Returns
    -------
    pathlib.Path
        The executable ``rcopt_example``.

    Raises
    ------
    CompilerNotFoundError
        Without a C compiler.
    BuildError
        When the compiler fails or warns (the message has its first diagnostics).
    """
    cc = require_compiler("build the generated controller")
    pkg = Path(package_dir)
    out = Path(build_dir) if build_dir is not None else pkg
    out.mkdir(parents=True, exist_ok=True)
    exe = out / "rcopt_example"

    def build(target: Path) -> None:
        proc = subprocess.run(
            [cc, *cflags, "-o", str(target), *[str(pkg / s) for s in _SOURCES], "-lm"],
            capture_output=True, text=True, check=False,
        )
        if proc.returncode != 0 or proc.stderr.strip():
            raise BuildError(
                f"{cc} {' '.join(cflags)} failed on {pkg} (exit {proc.returncode}): "
                f"{proc.stderr.strip()[:800]}; expected the generated package to compile "
                "cleanly."
            )

    # the same sources and headers, compiler and flags make the same program: built once
    files = sorted(p for p in pkg.iterdir() if p.is_file() and p.suffix in (".c", ".h"))
    key = [cc, *cflags, *_SOURCES, *(x for p in files for x in (p.name, p.read_bytes()))]
    return cached_executable("example", key, exe, build)


def run_example(executable: str | Path, trials: int = 1, *, continuous: bool = False,
                u_l_table: str | Path | None = None, log: str | Path | None = None
                ) -> list[float]:
    """Run the example for ``trials`` trials and return the RMS error it prints per trial, rad.

    Parameters
    ----------
    executable : str or pathlib.Path
        The example built by :func:`build_example`.
    trials : int
        Trials to run, learning in between with ``rcopt_ilc_update``.
    continuous : bool
        Run the continuous-time check instead (one value: the RMS error of rcopt.simulation's
        loop for the compiled-in trial).
    u_l_table : str or pathlib.Path, optional
        Run one trial with the feed-forward of this table file instead
        (``rcopt_example --u-l FILE``: read, loaded with ``rcopt_set_feedforward``; the file
        of :func:`rcopt.learning.table.write_u_l_table` or
        :func:`~rcopt.learning.table.law_table`).
    log : str or pathlib.Path, optional
        With ``u_l_table``: write that trial's e, de, u_l and tau_hat to this file
        (``--log``; read it with :func:`rcopt.learning.table.read_trial_log`).

    Returns
    -------
    list of float
        One RMS error per trial, rad.

    Raises
    ------
    BuildError
        If the example exits non-zero or prints no RMS error.
    """
    if u_l_table is not None and continuous:
        raise InputError("run_example got continuous=True and a u_l_table; expected one of "
                         "them (the continuous-time check runs the simulation's own u_l).")
    if log is not None and u_l_table is None:
        raise InputError("run_example got a log but no u_l_table; expected both (the trial "
                         "log is written by `rcopt_example --u-l FILE --log LOG`).")
    if u_l_table is not None:
        argv = [str(executable), "--u-l", str(u_l_table)]
        argv += [] if log is None else ["--log", str(log)]
    else:
        argv = [str(executable), "--continuous" if continuous else str(int(trials))]
    proc = subprocess.run(argv, capture_output=True, text=True, check=False)
    pattern = r"^continuous-time trial .*RMS error (\S+) rad" if continuous else (
        r"^trial \d+ .*RMS error (\S+) rad")
    if proc.returncode != 0:
        raise BuildError(
            f"{executable} exited with {proc.returncode}: {proc.stderr.strip()[:300]}; "
            "expected 0."
        )
    values = [float(m) for m in re.findall(pattern, proc.stdout, re.M)]
    if not values:
        raise BuildError(
            f"{' '.join(argv)} printed no RMS error: {proc.stdout.strip()[:300]!r}; expected "
            "lines like 'trial 1 ...: RMS error <x> rad'."
        )
    return values


def check_example(package: CodegenResult | CodegenPackage) -> tuple[float, float]:
    """Build the example of a package in a temporary folder and check its two trials.

    Parameters
    ----------
    package : CodegenResult or CodegenPackage
        A package written by :func:`rcopt.codegen.write_package` (its ``out_dir`` is built),
        or one in memory from :func:`rcopt.codegen.build_package` (its files are written into
        the temporary build folder first).

    Returns
    -------
    rel_sampled : float
        Relative difference of the example's RMS error (sampled-data controller) to
        :attr:`CodegenResult.rms_sampled_rad` (the Python side of the same loop).
    rel_continuous : float
        Relative difference of ``rcopt_example --continuous`` to
        :attr:`CodegenResult.rms_continuous_rad` (``rcopt simulate``, same trial).

    Both agree when at most :data:`CHECK_RTOL`.

    Raises
    ------
    CompilerNotFoundError
        Without a C compiler.
    BuildError
        When the package does not compile cleanly or the example fails.
    """
    with tempfile.TemporaryDirectory(prefix="rcopt-codegen-build-") as tmp:
        if isinstance(package, CodegenPackage):
            result = package.result
            src = Path(tmp) / "package"
            src.mkdir()
            for name, content in package.files.items():
                (src / name).write_bytes(content)
        else:
            result = package
            if result.out_dir is None:
                raise InputError(
                    "the CodegenResult passed was kept in memory (out_dir None); expected a "
                    "written package, or pass the CodegenPackage of build_package."
                )
            src = result.out_dir
        exe = build_example(src, Path(tmp) / "build")
        rms_c = run_example(exe, 1)[0]
        rms_cont = run_example(exe, continuous=True)[0]
    return (abs(rms_c - result.rms_sampled_rad) / result.rms_sampled_rad,
            abs(rms_cont - result.rms_continuous_rad) / result.rms_continuous_rad)


@dataclass(frozen=True, kw_only=True)
class HostLearning:
    """The trials of :func:`learn_on_host`: the target's RMS errors and the law's last state."""

    rms_rad: np.ndarray
    """RMS error of each trial the example ran, shape (n_trials,), rad."""
    state: Any = field(repr=False)
    """The law's state after the last update: its u_l is that of the next trial."""
    update_s: np.ndarray
    """Wall time of each update on the host, shape (n_trials,), s."""


def learn_on_host(
    executable: str | Path, law: Any, state: Any, n_trials: int, folder: str | Path,
) -> HostLearning:
    """Trials on the target with the learning law's update on the host in between.

    The loop a model-based law runs in deployment, with the package's example as the target:
    per trial, :func:`~rcopt.learning.table.law_table` writes the law's u_l, the example
    loads it (``rcopt_set_feedforward``), runs the trial against its plant and writes the
    trial's e, de, u_l and tau_hat (``--u-l FILE --log LOG``), and the host reads them
    (:func:`~rcopt.learning.table.read_trial_log`) and updates the law.

    Parameters
    ----------
    executable : str or pathlib.Path
        The example (:func:`build_example`).
    law : rcopt.learning.LearningLaw
        The law (:func:`rcopt.simulation.learning_law` of the package's trial setup).
    state : object
        Its state before the first trial (:func:`rcopt.learning.table.state_of_table` of the
        package's compiled-in u_l, say).
    n_trials : int
        Trials to run; the law is updated after each.
    folder : str or pathlib.Path
        Where ``u_l.bin`` and ``trial.bin`` are written (an existing folder).

    Returns
    -------
    HostLearning
    """
    from rcopt.learning.table import law_table, read_trial_log

    count = int(check_scalar("n_trials", n_trials, integer=True, positive=True))
    work = Path(folder)
    table, log = work / "u_l.bin", work / "trial.bin"
    rms, update_s = [], []
    for _ in range(count):
        u_l = law_table(law, state, table)
        rms.append(run_example(executable, u_l_table=u_l, log=log)[0])
        shape = law.learning_input(state).shape
        t0 = time.perf_counter()
        state = law.update(state, read_trial_log(log, *shape))
        update_s.append(time.perf_counter() - t0)
    return HostLearning(rms_rad=np.array(rms), state=state, update_s=np.array(update_s))
