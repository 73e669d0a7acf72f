"""Package assembly: the C99 package of a problem as files in memory, and its memory numbers.

The package's hand-written C, the example, the build files and the README are templates under
``rcopt/codegen/templates/`` (``<file>.in``, :class:`string.Template` syntax: ``$name`` is
substituted, ``$$`` is a literal ``$``), read with :mod:`importlib.resources`; the CasADi-
generated C and the tables are added by :func:`build_package`.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache
from importlib import resources
from pathlib import Path
from string import Template
from typing import Any

import casadi as ca
import numpy as np

from rcopt._output import atomic_output_dir, check_output_dir
from rcopt._validation import check_choice, check_scalar
from rcopt.codegen._cgen import _c_array, _c_vec, _function_body, _generate, _work_sizes
from rcopt.codegen._functions import observer_estimate_function, simulation_step_function
from rcopt.errors import InputError
from rcopt.ilc import q_filter_pole
from rcopt.problem import ProblemSpec
from rcopt.sampled_loop import SampledDataLoop
from rcopt.simulation import SimulationResult, simulate
from rcopt.trial import TrialSetup

#: The package's files made from a template, each from ``rcopt/codegen/templates/<name>.in``.
TEMPLATES = (
    "rcopt_controller.h", "rcopt_controller.c", "rcopt_plant.h", "rcopt_plant.c", "main.c",
    "Makefile", "CMakeLists.txt", "README.md",
)


#: The learning laws of ``[ilc].law`` as the package's README names them.
_LAW_NAMES = {"pd": "anticipatory PD", "gradient": "gradient", "norm-optimal": "norm-optimal"}


@cache
def _template(name: str) -> Template:
    """The template of package file ``name`` (package data, read once)."""
    path = resources.files("rcopt.codegen").joinpath("templates").joinpath(name + ".in")
    return Template(path.read_text(encoding="utf-8"))


@dataclass(frozen=True, kw_only=True)
class PackageMemory:
    """Memory of the generated controller, in bytes (doubles are 8 bytes)."""

    tables: int
    """Compiled-in const tables: q_r, dq_r, ddq_r, u_l and the learning state v."""
    controller_state: int
    """Caller's controller state: observer z and z_next, tau, tables struct."""
    step_work: int
    """Work memory of one controller step, passed in by the caller (RCOPT_STEP_WORK_SIZE)."""
    step_locals: int
    """Local doubles of the generated step (on the stack or in registers), times 8."""
    learning: int
    """Caller's buffers to learn on the target: e, de, v, u_l tables and the ILC work."""


@dataclass(frozen=True, kw_only=True)
class CodegenResult:
    """What :func:`build_package` generated (and :func:`write_package` wrote), and the numbers
    it checked."""

    out_dir: Path | None
    """The package folder, or None for a package kept in memory (:func:`build_package`)."""
    files: tuple[str, ...]
    """File names in the package."""
    trial: int
    """The trial of the ILC run whose u_l is compiled in."""
    rms_continuous_rad: float
    """RMS error of that trial in ``rcopt simulate --iterations trial`` (continuous-time
    controller, learning in its own loop), rad."""
    rms_sampled_rad: float
    """RMS error of the trial with the sampled-data controller and the compiled-in u_l
    (:class:`SampledDataLoop`): what the example prints, rad."""
    learning: str
    """Where u_l was learned: ``"sampled"`` or ``"simulation"``."""
    law: str = "pd"
    """The learning law whose u_l is compiled in: ``[ilc].law`` (``"pd"``, ``"gradient"`` or
    ``"norm-optimal"``)."""
    law_description: str = ""
    """That law and its settings, one line (:meth:`rcopt.learning.LearningLaw.describe_gains`
    of the law that learned the compiled-in u_l)."""
    u_l_simulation: np.ndarray = field(repr=False)
    """u_l of the trial in rcopt.simulation (the example's ``--continuous`` check uses it)."""
    u_l: np.ndarray | None = field(default=None, repr=False)
    """The compiled-in u_l (``rcopt_u_l_table``), shape (N + 1, n_joints), N m: where a
    host-side law continues from (:func:`rcopt.learning.table.state_of_table`)."""
    n_samples: int
    """N + 1."""
    memory: PackageMemory
    """Memory the controller needs."""
    loop: SampledDataLoop = field(repr=False)
    """The Python side of the loop (oracle of the C)."""
    v: np.ndarray = field(repr=False)
    """The compiled-in learning state of the trial, shape (N + 1, n_joints)."""
    noise: np.ndarray | None = field(repr=False)
    """The plant noise of the trial compiled into the example, or None."""

    def summary(self) -> str:
        """A few lines for the command line: the law, and which two RMS errors are compared.

        Both RMS errors are of the same law and the same trial; the first is the continuous-
        time controller of ``rcopt simulate``, the second the sampled-data controller of the
        package (the Python side of the C example) with the compiled-in u_l, which was learned
        either in the sampled loop itself or in the simulation (:attr:`learning`).
        """
        rel = (self.rms_sampled_rad - self.rms_continuous_rad) / self.rms_continuous_rad
        m = self.memory
        where = "package in memory" if self.out_dir is None else f"wrote {self.out_dir}"
        if self.learning == "sampled":
            how = (f"u_l learned by the {self.law} law in the sampled loop from u_l = 0, as "
                   "rcopt_ilc_update learns on the target")
        else:
            how = f"u_l of trial {self.trial} of the {self.law} law in rcopt simulate"
        lines = [
            f"{where} ({len(self.files)} files): controller of trial {self.trial}, "
            f"{self.n_samples} samples, learning law {self.law}",
            f"RMS error trial {self.trial}: {self.rms_continuous_rad:.10g} rad (rcopt simulate, "
            f"continuous-time controller, {self.law} law)",
            f"RMS error trial {self.trial}: {self.rms_sampled_rad:.10g} rad (sampled-data "
            f"controller, Python, {how}), {rel:+.3g} relative",
        ]
        if self.law != "pd":
            lines.append(
                f"between trials: the {self.law} update runs on a host (it needs CasADi), the "
                "target loads each new u_l with rcopt_set_feedforward (rcopt.learning.table, "
                "./rcopt_example --u-l FILE; docs/codegen.md)"
            )
        lines.append(
            f"memory: tables {m.tables} B const, state {m.controller_state} B, step work "
            f"{m.step_work} B (+ {m.step_locals} B of locals), learning buffers {m.learning} B"
        )
        return "\n".join(lines)


@dataclass(frozen=True, kw_only=True)
class CodegenPackage:
    """The generated package in memory: its files and the numbers checked while generating it."""

    files: Mapping[str, bytes] = field(repr=False)
    """File name -> content (UTF-8 text as bytes), the files of one folder."""
    result: CodegenResult
    """The package's numbers (:class:`CodegenResult`, with ``out_dir`` None)."""

    def write(self, out_dir: str | Path, *, force: bool = False) -> CodegenResult:
        """Write the files into ``out_dir``, atomically; returns the result with ``out_dir``.

        Raises
        ------
        OutputExistsError
            If ``out_dir`` exists, is not an empty folder and ``force`` is False.
        """
        out = Path(out_dir)
        with atomic_output_dir(out, force=force) as tmp:
            for name, content in self.files.items():
                (tmp / name).write_bytes(content)
        return dataclasses.replace(self.result, out_dir=out)


def build_package(
    spec: ProblemSpec,
    *,
    iterations: int | None = None,
    reference: Any | None = None,
    learning: str | None = None,
    simulation: SimulationResult | None = None,
    duration_s: float | None = None,
    setup: TrialSetup | None = None,
) -> CodegenPackage:
    """Generate the C99 controller package of ``spec`` in memory.

    The package (see :mod:`rcopt.codegen`) has the learning input u_l of the last trial of an
    ILC run of the problem's learning law (``[ilc].law``) compiled in.
    :func:`rcopt.simulation.simulate` runs that ILC with the continuous-time controller
    (:attr:`CodegenResult.rms_continuous_rad`), unless its result is passed as
    ``simulation``: then it is reused, not run again.

    The PD law (``"pd"``) can also learn in the sampled-data loop itself, what its C update
    ``rcopt_ilc_update`` does on the target (``learning="sampled"``, its default). A
    model-based law (``"gradient"``, ``"norm-optimal"``) needs the model and CasADi for its
    update, so it runs on a host, not in the package: its compiled-in u_l is that of its own
    trials in the simulation (``learning="simulation"``, its default and its only choice),
    and the target takes each later u_l through ``rcopt_set_feedforward``
    (:mod:`rcopt.learning.table`; docs/codegen.md).

    Parameters
    ----------
    spec : ProblemSpec
        The problem.
    iterations : int, optional
        Trials of the ILC run whose last u_l is compiled in (1: u_l = 0); default
        ``[ilc].iterations``, or the trials of ``simulation``.
    reference : callable or tuple, optional
        As for :func:`rcopt.simulation.simulate` (with ``simulation``: the reference it ran on).
    learning : {"sampled", "simulation"}, optional
        Where the compiled-in u_l is learned: ``"sampled"`` by the sampled-data loop itself
        with the PD law (:meth:`rcopt.sampled_loop.SampledDataLoop.run_trials` from u_l = 0,
        what ``rcopt_ilc_update`` does on the target; the default for ``[ilc].law = "pd"``),
        ``"simulation"`` by :func:`rcopt.simulation.simulate` with ``[ilc].law`` (the
        continuous-time controller; that u_l fits the sampled loop less well, see
        docs/codegen.md; the default, and the only choice, for a model-based law).
    simulation : SimulationResult, optional
        A finished ILC run of ``spec`` on ``reference`` (:func:`rcopt.pipeline.design` passes
        the best method's): its last trial's u_l and RMS error are used, nothing is simulated.
    duration_s : float, optional
        Trial duration, s (default ``spec.duration_s``; the reference's own duration for a
        design with ``[design].free_duration``).
    setup : rcopt.trial.TrialSetup, optional
        The trial setup (:func:`rcopt.trial.trial_setup`) instead of ``reference`` and
        ``duration_s``: the package, its sampled-data loop and the simulation then share one
        horizon, reference, learning law and noise.

    Returns
    -------
    CodegenPackage

    Raises
    ------
    InputError
        If ``simulation`` does not fit: another number of trials than ``iterations``, or
        another sample grid than the trial's; or ``learning="sampled"`` with a model-based
        ``[ilc].law``.

    Examples
    --------
    >>> from rcopt.problem import load_problem, problems_dir
    >>> from rcopt.simulation import simulate
    >>> spec = load_problem(problems_dir() / "painting.toml")
    >>> sim = simulate(spec, iterations=2, progress=False)
    >>> pkg = build_package(spec, simulation=sim, learning="simulation")
    >>> pkg.result.trial, bool(pkg.result.rms_continuous_rad == sim.rms_rad[-1])
    (2, True)
    >>> sorted(pkg.files)[:3]
    ['CMakeLists.txt', 'Makefile', 'README.md']
    """
    learn = _learning_for(spec, learning)
    loop = SampledDataLoop(spec, reference=reference, duration_s=duration_s, setup=setup)
    N = loop.n_steps
    if simulation is None:
        n_trials = spec.ilc.iterations if iterations is None else int(
            check_scalar("iterations", iterations, integer=True, positive=True)
        )
        sim = simulate(spec, setup=loop.setup, iterations=n_trials, progress=False)
    else:
        sim = simulation
        if iterations is not None and int(
            check_scalar("iterations", iterations, integer=True, positive=True)
        ) != sim.n_trials:
            raise InputError(
                f"iterations = {iterations}, but the simulation passed ran {sim.n_trials} "
                "trials; expected the same number, or iterations=None."
            )
    sim_u_l = np.asarray(sim.last.u_l, dtype=float)
    if sim_u_l.shape != (N + 1, spec.n_joints):
        raise InputError(
            f"the simulation passed has u_l of shape {sim_u_l.shape}; expected "
            f"({N + 1}, {spec.n_joints}), the samples of a {N * loop.sample_time_s:g} s trial. "
            "Pass the duration_s it ran over."
        )
    trial = sim.n_trials
    noise = loop.setup.noise(trial)  # the noise rcopt.simulation applied in that trial
    law = spec.ilc.law
    if learn == "simulation":
        # the law's own u_l of the trials the simulation reports (sim.last: trial n_trials)
        u_l = sim_u_l
        sampled = loop.run_trial(u_l, noise=noise)
        described = sim.learning
    else:
        sampled = loop.run_trials(loop.law.initial_state(N + 1), trial, noise=noise)[-1]
        u_l = sampled.u_l
        described = loop.law.describe_gains()
    v = loop.state_from_u_l(u_l)
    texts, memory = _package_files(spec, loop, u_l, v, noise, trial, learn, sim_u_l,
                                   law_description=described)
    files = {name: text.encode("utf-8") for name, text in texts.items()}
    result = CodegenResult(
        out_dir=None, files=tuple(sorted(files)), trial=trial,
        rms_continuous_rad=float(sim.rms_rad[-1]), rms_sampled_rad=sampled.rms_rad,
        n_samples=N + 1, memory=memory, loop=loop, v=v, noise=noise, learning=learn,
        u_l_simulation=sim_u_l, law=law, law_description=described, u_l=u_l,
    )
    return CodegenPackage(files=files, result=result)


def _learning_for(spec: ProblemSpec, learning: str | None) -> str:
    """``learning`` checked against ``[ilc].law`` (None: that law's default)."""
    law = spec.ilc.law
    if learning is None:
        return "sampled" if law == "pd" else "simulation"
    learn = check_choice("learning", learning, ("sampled", "simulation"))
    if learn == "sampled" and law != "pd":
        raise InputError(
            f'{spec.source}: [ilc].law = "{law}" with learning="sampled": the sampled-data '
            "loop learns with the PD law only (rcopt_ilc_update, the update the target runs "
            f'itself); expected learning="simulation" (the default for the {law} law: the u_l '
            "of its own trials in rcopt simulate), or [ilc].law = \"pd\"."
        )
    return learn


def write_package(
    spec: ProblemSpec,
    out_dir: str | Path,
    *,
    iterations: int | None = None,
    force: bool = False,
    reference: Any | None = None,
    learning: str | None = None,
    simulation: SimulationResult | None = None,
    duration_s: float | None = None,
    setup: TrialSetup | None = None,
) -> CodegenResult:
    """Generate the C99 controller package of ``spec`` into ``out_dir``, atomically.

    :func:`build_package`, then :meth:`CodegenPackage.write`: the files go into a temporary
    folder next to ``out_dir``, which is renamed into place (``out_dir`` is checked before any
    work).

    Parameters
    ----------
    spec : ProblemSpec
        The problem.
    out_dir : str or pathlib.Path
        Folder to create; it may exist if empty, or with ``force``.
    iterations, reference, learning, simulation, duration_s, setup
        As for :func:`build_package`.
    force : bool
        Replace a non-empty ``out_dir``.

    Returns
    -------
    CodegenResult

    Raises
    ------
    OutputExistsError
        If ``out_dir`` exists, is not an empty folder and ``force`` is False.
    """
    out = Path(out_dir)
    check_output_dir(out, force=force)
    package = build_package(spec, iterations=iterations, reference=reference, learning=learning,
                            simulation=simulation, duration_s=duration_s, setup=setup)
    return package.write(out, force=force)


def _package_files(
    spec: ProblemSpec,
    loop: SampledDataLoop,
    u_l: np.ndarray,
    v: np.ndarray,
    noise: np.ndarray | None,
    trial: int,
    learn_where: str = "sampled",
    u_l_simulation: np.ndarray | None = None,
    *,
    law_description: str | None = None,
) -> tuple[dict[str, str], PackageMemory]:
    """The package's files (name -> text) and its memory numbers."""
    from rcopt import __version__

    n = loop.n_joints
    N = loop.n_steps
    fns = loop.functions
    ctl = [fns["step"], fns["observer_init"]] + ([fns["ilc_scale"]] if "ilc_scale" in fns else [])
    ctl.append(observer_estimate_function(spec))
    ctl_c, ctl_h = _generate(ctl, "rcopt_controller_casadi")
    sim_fn, _ = simulation_step_function(spec)
    plant_c, plant_h = _generate([fns["plant"], sim_fn], "rcopt_plant_casadi")
    sim_sz = _work_sizes(plant_c, "rcopt_sim_rk4")
    sim_x0 = np.concatenate([loop.x0, loop.z0])
    ref_mid = np.hstack([a[1::2] for a in loop.reference_half])  # (N, 3n) at t_k + h/2
    u_sim = u_l if u_l_simulation is None else u_l_simulation
    step = _work_sizes(ctl_c, "rcopt_ctl_step")
    init = _work_sizes(ctl_c, "rcopt_obs_init")
    estimate = _work_sizes(ctl_c, "rcopt_obs_estimate")
    plant = _work_sizes(plant_c, "rcopt_plant_rk4")
    scale = _work_sizes(ctl_c, "rcopt_ilc_scale") if "ilc_scale" in fns else None
    locals_step = len(set(re.findall(r"\ba(\d+)\b", _function_body(ctl_c, fns["step"]))))
    n_obs = loop.n_states
    q_filter = spec.ilc.q_filter_cutoff_hz is not None
    scale_offset = N + 1 if q_filter else 0
    ilc_work = max(1, scale_offset + (scale["sz_w"] if scale else 0))
    step_work = max(1, step["sz_w"])

    def alloc(x: int) -> int:
        return max(1, x)

    version = __version__
    common = {"task": spec.task.name, "version": version, "source": spec.source}
    header = _template("rcopt_controller.h").substitute(
        common, n=n, n_obs=n_obs, n_samples=N + 1, h=repr(loop.sample_time_s),
        scaled=int(spec.ilc.form == "scaled"), delta=loop.law.delta, q_filter=int(q_filter),
        trial=trial, state_size=alloc(n_obs), step_work=step_work, ilc_work=ilc_work,
        observer=spec.observer.effective_form,
    )
    q_pole = q_filter_pole(spec.ilc.q_filter_cutoff_hz, loop.sample_time_s) if q_filter else 0.0
    sizes: dict[str, Any] = {}
    for tag, sz in (("step", step), ("init", init), ("scale", scale or step),
                    ("est", estimate)):
        sizes.update({
            f"{tag}_sz_arg": alloc(sz["sz_arg"]), f"{tag}_sz_res": alloc(sz["sz_res"]),
            f"{tag}_sz_iw_alloc": alloc(sz["sz_iw"]), f"{tag}_sz_w_alloc": alloc(sz["sz_w"]),
        })
    source = _template("rcopt_controller.c").substitute(
        common, kp=_c_vec(loop.law.kp), kd=_c_vec(loop.law.kd), q_pole=repr(q_pole),
        scale_work_offset=scale_offset, **sizes,
    )
    data = "\n".join([
        f"/* rcopt_controller_data.c: const tables of task \"{spec.task.name}\" (rcopt "
        f"{version}), {N + 1} samples x {n} joints, row-major. Do not edit. */",
        '#include "rcopt_controller.h"',
        "",
        _c_array("rcopt_q_r_table", loop.q_r, "reference q_r(t_k), rad"),
        _c_array("rcopt_dq_r_table", loop.dq_r, "reference rate dq_r(t_k), rad/s"),
        _c_array("rcopt_ddq_r_table", loop.ddq_r, "reference acceleration ddq_r(t_k), rad/s^2"),
        _c_array("rcopt_u_l_table", u_l, f"learned feed-forward u_l of trial {trial}, N m"),
        _c_array("rcopt_ilc_state_table", v, f"learning state v of trial {trial}"),
    ])
    plant_data = "\n".join([
        f"/* rcopt_plant_data.c: noise torque of trial {trial} for the example. Do not edit. */",
        '#include "rcopt_controller.h"',
        '#include "rcopt_plant.h"',
        "",
        _c_array("rcopt_plant_noise_table", noise if noise is not None else np.zeros(1),
                 "noise torque per sample, N m"),
        _c_array("rcopt_sim_ref_mid_table", ref_mid,
                 "q_r, dq_r, ddq_r at t_k + h/2 (N rows of 3 n), for --continuous"),
        _c_array("rcopt_sim_u_l_table", u_sim,
                 f"u_l of trial {trial} in rcopt.simulation, N m, for --continuous"),
    ])
    plant_header = _template("rcopt_plant.h").substitute(
        common, nx=2 * n, has_noise=int(noise is not None), sim_nx=sim_x0.size
    )
    plant_source = _template("rcopt_plant.c").substitute(
        common, x0=_c_vec(loop.x0), sz_arg=alloc(plant["sz_arg"]), sz_res=alloc(plant["sz_res"]),
        sz_iw_alloc=alloc(plant["sz_iw"]), sz_w_alloc=alloc(plant["sz_w"]),
        sim_x0=_c_vec(sim_x0), sim_sz_arg=alloc(sim_sz["sz_arg"]),
        sim_sz_res=alloc(sim_sz["sz_res"]), sim_sz_iw_alloc=alloc(sim_sz["sz_iw"]),
        sim_sz_w_alloc=alloc(sim_sz["sz_w"]),
    )
    table_b = 8 * (N + 1) * n
    memory = PackageMemory(
        tables=5 * table_b,
        controller_state=8 * (2 * alloc(n_obs) + n) + 32,
        step_work=8 * step_work,
        step_locals=8 * locals_step,
        learning=4 * table_b + 8 * ilc_work,
    )
    law = spec.ilc.law
    pd = loop.law.describe_gains()
    if law == "pd":
        between = ("Between trials `rcopt_ilc_update` runs this anticipatory PD law on the "
                   f"target (rcopt docs/formulation.md §3; {pd}).")
    else:
        between = (f"Between trials the {_LAW_NAMES[law]} update needs the model and CasADi: "
                   "it runs on a host, on the trial's measurements (e, de, u_l and the "
                   "observer's tau_hat), and the target loads each new u_l with "
                   "`rcopt_set_feedforward` (below; rcopt docs/codegen.md). "
                   "`rcopt_ilc_update` in this package is not that law: it is the paper's "
                   f"anticipatory PD law with the file's `[ilc]` gains ({pd}).")
    readme = _template("README.md").substitute(
        common, observer=spec.observer.effective_form,
        h=repr(loop.sample_time_s), n_samples=N + 1, n=n, trial=trial, law=law,
        law_name=_LAW_NAMES[law], law_description=law_description or pd, between=between,
        casadi=ca.__version__, learn_where=(
            "sampled-data loop of this package, from u_l = 0, as `rcopt_ilc_update` learns on "
            "the target" if learn_where == "sampled" else
            "continuous-time loop of `rcopt simulate`, in the trials it reports"),
        scale_name=", `rcopt_ilc_scale`" if scale else "", tables_b=memory.tables,
        state_b=8 * n_obs, tau_b=8 * n, work_b=memory.step_work, locals=locals_step,
        learning_b=memory.learning,
    )
    files = {
        "README.md": readme,
        "rcopt_controller.h": header,
        "rcopt_controller.c": source,
        "rcopt_controller_casadi.c": ctl_c,
        "rcopt_controller_casadi.h": ctl_h,
        "rcopt_controller_data.c": data,
        "rcopt_plant.h": plant_header,
        "rcopt_plant.c": plant_source,
        "rcopt_plant_casadi.c": plant_c,
        "rcopt_plant_casadi.h": plant_h,
        "rcopt_plant_data.c": plant_data,
        "main.c": _template("main.c").substitute(common),
        "Makefile": _template("Makefile").substitute(common),
        "CMakeLists.txt": _template("CMakeLists.txt").substitute(common),
    }
    return files, memory

