"""The ``rcopt`` command line.

Thin by design: each subcommand parses its arguments, calls the library, prints, and returns an
exit code. Exit codes:

- 0: done, and the result is what was asked for (learning converged, design certified);
- 1: done, but the result falls short (not converged, not certified, the C example disagrees);
- 2: bad input: any :class:`rcopt.errors.RcoptError` (a malformed problem file, an output folder
  that cannot be written, an infeasible design, a missing compiler) becomes one line on stderr
  (``--debug``, before or after the subcommand, shows the traceback instead);
- 130 / 143: interrupted by SIGINT (Ctrl-C) / SIGTERM, with one line on stderr.

Only this module knows about argv, flags and exit codes: library errors name files, keys and
values, and the command line adds the flag they came from (``--task``, ``--out``). The
numerical stack is imported inside the handlers, so ``rcopt --help`` and ``rcopt --version``
start in a fraction of a second.

Examples
--------
>>> from rcopt.cli import build_parser
>>> args = build_parser().parse_args(["check", "--task", "painting"])
>>> args.command, args.task
('check', 'painting')
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

from rcopt import _interrupt
from rcopt._heartbeat import Heartbeat
from rcopt._version import __version__
from rcopt.errors import InputError, OutputExistsError, ProblemFileError, RcoptError

if TYPE_CHECKING:  # pragma: no cover
    from rcopt._background import Worker
    from rcopt.pipeline import DesignResult, StageEvent
    from rcopt.problem import ProblemSpec
    from rcopt.report_figures import RenderedFigure

__all__ = ["main", "build_parser", "resolve_task"]


# --------------------------------------------------------------------------------------------
# Shared pieces: --task, --out, preflight
# --------------------------------------------------------------------------------------------


def resolve_task(task: str) -> Path:
    """Turn ``--task NAME|PATH`` into a file path; the error names the flag.

    See :func:`rcopt.problem.resolve_task` for the rule (a path, or a shipped task's name).
    """
    from rcopt.problem import resolve_task as _resolve

    if not task.strip():  # it read as the current folder ('.: cannot be read')
        raise ProblemFileError(f"--task {task!r}: an empty name; expected a shipped task's name "
                               "(see `rcopt tasks`) or the path to a TOML problem file.")
    try:
        return _resolve(task)
    except ProblemFileError as err:
        raise ProblemFileError(f"--task {err}") from err


def _load(args: argparse.Namespace) -> ProblemSpec:
    """Load and validate ``--task``; a designed Q-filter cutoff is designed here, once."""
    from rcopt.problem import load_problem
    from rcopt.q_filter import resolve_q_filter

    spec, choice = resolve_q_filter(load_problem(resolve_task(args.task)))
    if choice is not None:
        print(choice.reason, file=sys.stderr)
    return spec


def _preflight(spec: ProblemSpec, command: str) -> None:
    """Refuse at once what ``command`` would refuse later (the same checks as ``rcopt check``)."""
    from rcopt.preflight import preflight

    preflight(spec, command)


def _check_out(out: str | Path, *, force: bool = False) -> Path:
    from rcopt._output import check_output_dir

    if not str(out).strip():
        raise InputError(f"--out {str(out)!r}: an empty path; expected a folder path.")
    return check_output_dir(out, force=force)


def _check_study_out(out: str | Path) -> Path:
    """``rcopt sweep``'s folder: new, empty, or an earlier study's (a rerun resumes it), and
    writable: checked before the cluster starts, as the other commands check ``--out``."""
    import tempfile

    from rcopt._output import check_output_dir

    path = Path(out)
    if not str(out).strip():
        raise InputError(f"--out {str(out)!r}: an empty path; expected a folder path.")
    if not path.is_dir():
        return check_output_dir(path)  # refuses a file, a folder under a file, an unwritable
        # parent
    # an existing folder is written into in place (a non-empty one that holds no study is
    # refused by the study itself): it must be writable
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".rcopt-probe-", dir=path))
    except OSError as err:
        raise OutputExistsError(
            f"{path}: is not writable ({err.strerror}); expected a writable folder for the "
            "study (a new one, or an earlier study's to resume).",
            path=path, reason="unwritable",
        ) from err
    return path


def _count(minimum: int = 1) -> Callable[[str], int]:
    """The ``type`` of a count flag (``--iterations``, ``--samples``, ``--workers``): a whole
    number >= ``minimum``, refused while the command line is parsed, in one line
    (:meth:`_Parser.error`) that names the flag, the value and what was expected."""

    def whole_number(text: str) -> int:
        expected = f"expected a whole number >= {minimum}."
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"= {text!r}; {expected}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"= {value}; {expected}")
        return value

    return whole_number


def _parse_methods(text: str | None) -> list[str] | None:
    """``--methods cubic,quintic`` as a list, refused at once if it names no spline method."""
    if text is None:
        return None
    from rcopt.problem import SPLINE_METHODS

    methods = [m.strip() for m in text.split(",") if m.strip()]
    expected = ("expected a comma-separated list of distinct spline methods from "
                f"{', '.join(SPLINE_METHODS)}.")
    if not methods:
        raise InputError(f"--methods = {text!r}; {expected}")
    for m in methods:
        if m not in SPLINE_METHODS:
            raise InputError(f"--methods = {text!r}: {m!r} is not a spline method; {expected}")
    if len(set(methods)) != len(methods):
        raise InputError(f"--methods = {text!r} repeats a method; {expected}")
    return methods


def _require_scope(spec: ProblemSpec, scope: str) -> None:
    """``--scope set`` needs the file's ``[uncertainty]``: refused before any work."""
    if scope == "set" and spec.uncertainty is None:
        raise ProblemFileError(
            f"{spec.source}: no [uncertainty] section; --scope set certifies every plant of "
            "that set (ranges of link masses, inertias and a payload, docs/problem-format.md). "
            "Add one, or use --scope plant."
        )


def _out_message(err: OutputExistsError) -> str:
    """The library's message with the flag it came from and the flag that would help."""
    text = str(err)
    message = text if text.startswith("--out ") else f"--out {text}"  # rcopt.sweep's name it
    if err.reason == "not_empty":
        message += " Use --force to replace a folder rcopt wrote."
    return message


def _add_task(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--task",
        required=True,
        metavar="NAME|PATH",
        help="a shipped task name (see `rcopt tasks`) or a path to a TOML problem file",
    )


def _add_force(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--force",
        action="store_true",
        help="replace a non-empty --out folder that rcopt wrote (it holds a .rcopt-output file)",
    )


# --------------------------------------------------------------------------------------------
# Subcommands
# --------------------------------------------------------------------------------------------


def _cmd_tasks(args: argparse.Namespace) -> int:
    from rcopt.problem import list_problems, load_problem, problems_dir

    rows = []
    for name, path in list_problems():
        try:
            desc = load_problem(path).task.description
        except RcoptError as err:
            desc = f"(invalid: {err})"
        rows.append((name, desc))
    if not rows:
        print(f"no problem files found in {problems_dir()}", file=sys.stderr)
        return 1
    width = max(len(n) for n, _ in rows)
    for name, desc in rows:
        print(f"{name:<{width}}  {desc}")
    print(f"(files in {problems_dir()}; copy one to make your own)")
    return 0


def _cmd_check(args: argparse.Namespace) -> int:
    from rcopt.preflight import COMMANDS, preflight_problems
    from rcopt.problem import summarize

    spec = _load(args)
    problems = preflight_problems(spec)
    errors = [p for p in problems if p.is_error]
    if errors:
        raise InputError(errors[0].message)
    lines = summarize(spec).splitlines()
    if not problems:
        print("\n".join(lines))
        return 0
    refused = [c for c in COMMANDS if any(c in p.commands for p in problems)]
    accepted = [c for c in COMMANDS if c not in refused]
    lines[0] = (
        f"{spec.source}: valid for {', '.join(accepted) or 'no command'}; "
        f"refused by {', '.join(refused)}"
    )
    lines += [f"refused by {', '.join(p.commands)}: {' '.join(p.message.split())}"
              for p in problems]
    print("\n".join(lines))
    return 1


def _add_simulate(p: argparse.ArgumentParser) -> None:
    _add_task(p)
    p.add_argument(
        "--iterations", type=_count(), metavar="N",
        help="number of trials (default: [ilc].iterations)"
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        help="write metrics.json and last_trial.csv into this new (or empty) folder",
    )
    _add_force(p)
    p.add_argument("--no-progress", action="store_true",
                   help="hide the progress bar (on a terminal) or the 'still running' line "
                        "(elsewhere)")


def _cmd_simulate(args: argparse.Namespace) -> int:
    spec = _load(args)
    if args.out is not None:
        _check_out(args.out, force=args.force)
    _preflight(spec, "simulate")
    from rcopt.simulation import simulate, write_simulation

    # the bar shows on a terminal only: elsewhere (a log, CI) a line every DESIGN_HEARTBEAT_S
    quiet = args.no_progress or (hasattr(sys.stderr, "isatty") and sys.stderr.isatty())
    with Heartbeat("rcopt simulate: ... still running", f" (trials of {spec.source.name})",
                   None if quiet else DESIGN_HEARTBEAT_S):
        result = simulate(spec, iterations=args.iterations, progress=not args.no_progress)
    _interrupt.raise_if_interrupted()
    print(result.summary())
    if args.out is not None:
        print(f"wrote {write_simulation(result, args.out, force=args.force)}")
    # the same verdict as rcopt design's (pipeline.MethodResult.verdict): exit 1 when the last
    # trial's RMS error is above [ilc].converged_ratio of the first's
    limit = spec.ilc.converged_ratio
    ratio = float(result.rms_rad[-1] / result.rms_rad[0]) if result.n_trials > 1 else None
    if ratio is not None and not ratio <= limit:
        print(f"rcopt simulate: learning NOT converged: {spec.source}: last / first trial's "
              f"RMS error = {ratio:.3g} after {result.n_trials} trials; [ilc].converged_ratio "
              f"= {limit:g} is the goal (more --iterations, or the learning gains)",
              file=sys.stderr)
        return 1
    return 0


def _add_verify(p: argparse.ArgumentParser) -> None:
    _add_task(p)
    p.add_argument(
        "--out",
        metavar="DIR",
        help="write certificate.json, stability.md and the figure into this new (or empty) folder",
    )
    _add_force(p)
    _add_scope(p)
    p.add_argument(
        "--robustness",
        action="store_true",
        help="also find the largest uniform mass error and payload with monotone learning "
        "(about 1.5 s; rcopt design always does)",
    )
    p.add_argument(
        "--box",
        choices=("urdf", "task"),
        default="urdf",
        help="URDF arm: the joint box to certify over: the URDF's joint limits (default) or "
        "the task's (the path's inverse kinematics +- 0.1 rad, as rcopt design; whether the "
        "trials stay in it is checked by design, not by verify)",
    )
    p.add_argument(
        "--finite-trial",
        action="store_true",
        help="[ilc].law gradient or norm-optimal: also estimate the plant condition at the "
        "trial's own size N (Lanczos, a lower bound; 4-10 s on painting) beside the proven "
        "long-horizon symbol",
    )
    p.add_argument("--quiet", action="store_true",
                   help="no progress lines on stderr (the start line of --scope set and the "
                        "'still certifying' line of long work); stdout is the same")


def _add_scope(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scope",
        choices=("plant", "nominal", "set"),
        default="plant",
        help="what to certify: the plant of the file (default), the nominal model, or every "
        "plant of [uncertainty]",
    )


#: Seconds between two "still running" lines of a long rcopt design stage on stderr (a URDF
#: arm's simulation or codegen takes tens of seconds; painting's stages a few: no line), and of
#: rcopt codegen's and (off a terminal, without its bar) rcopt simulate's long work.
DESIGN_HEARTBEAT_S = 15.0
#: Seconds between two of rcopt verify's "still certifying" lines on stderr (a set-scope or a
#: URDF arm's certificate takes minutes; a planar file's a few seconds: no line).
VERIFY_HEARTBEAT_S = 15.0
#: What each --scope certifies, in verify's progress lines.
_VERIFY_SCOPES = {"plant": "the plant of the file", "nominal": "the nominal model",
                  "set": "every plant of [uncertainty]"}


def _cmd_verify(args: argparse.Namespace) -> int:
    spec = _load(args)
    if args.robustness and spec.robot.is_urdf:
        raise InputError(
            f"--robustness with {spec.source}: [robot].urdf = {spec.robot.urdf!r}; the "
            "robustness margins (largest mass error and payload) are computed for planar "
            "arms; expected a planar arm's problem file, or leave --robustness out."
        )
    if args.box == "task" and not spec.robot.is_urdf:
        raise InputError(
            f"--box task with {spec.source}: a planar arm's certificate covers every "
            "configuration already; expected a URDF arm's problem file, or leave --box out."
        )
    if args.box == "task" and spec.path is None:
        raise InputError(
            f"--box task with {spec.source}: no [path], so no task joint box (the path's "
            "inverse kinematics); expected a problem file with a 3-D [path], or --box urdf."
        )
    _require_scope(spec, args.scope)
    if args.finite_trial:  # refused for the PD law before any work
        from rcopt.law_comparison import check_finite_trial

        check_finite_trial(spec)
    if args.out is not None:
        _check_out(args.out, force=args.force)
    _preflight(spec, "verify")
    figure = None
    if args.out is not None and not spec.robot.is_urdf:  # matplotlib's import beside ours
        from rcopt._verify_figure import start_figure_worker

        figure = start_figure_worker()
    from rcopt.certificate import certify_problem, certify_urdf, write_verification

    what = _VERIFY_SCOPES[args.scope]
    if args.scope == "set" and not args.quiet:  # minutes: say so first (the heartbeat follows)
        print(f"rcopt verify: certifying {what} of {spec.source} (the set's LMIs take minutes "
              "on 2 cores) ...", file=sys.stderr, flush=True)
    with Heartbeat("rcopt verify: ... still certifying", f" ({what})",
                   None if args.quiet else VERIFY_HEARTBEAT_S):
        if spec.robot.is_urdf:  # over the URDF's or the task's joint box (docs/stability.md §7)
            box = None
            if args.box == "task":
                from rcopt.box_certificate import task_joint_box

                box = task_joint_box(spec)
            report = certify_urdf(spec, scope=args.scope, box=box)
        else:
            report = certify_problem(spec, scope=args.scope, robustness=args.robustness,
                                     figure=figure or args.out is not None)
            if spec.ilc.law != "pd":  # the law that runs decides (certificate.json's "law")
                from rcopt.law_comparison import certify_law

                report = certify_law(report, spec, finite_trial=args.finite_trial)
    _interrupt.raise_if_interrupted()
    print(report.summary())
    certified = report.certified
    if spec.ilc.law != "pd" and getattr(report, "law", None) is None:  # URDF: PD law's part
        from rcopt.law_comparison import law_conditions

        cond = law_conditions(spec, finite_trial=True) if args.finite_trial else law_conditions(
            spec)
        print("\n".join(cond.lines()))
        certified = certified and cond.holds
    if args.out is not None:
        print(f"wrote {write_verification(report, args.out, force=args.force)}")
    return 0 if certified else 1


def _add_design(p: argparse.ArgumentParser) -> None:
    _add_task(p)
    p.add_argument(
        "--out",
        metavar="DIR",
        help="the report folder, new or empty (default: runs/<task>-<UTC time>)",
    )
    p.add_argument(
        "--methods",
        metavar="M1,M2",
        help="comma-separated spline methods: cubic, improved, quintic, rational "
        "(default: [trajectory].methods)",
    )
    p.add_argument(
        "--placement",
        choices=("uniform", "nonuniform", "optimized"),
        help="control-point placement (default: [trajectory].placement)",
    )
    p.add_argument(
        "--iterations", type=_count(), metavar="N",
        help="trials per method (default: [ilc].iterations)"
    )
    p.add_argument("--no-codegen", action="store_true", help="skip the C code generation")
    p.add_argument(
        "--compare-placements",
        action="store_true",
        help="also design each method with the other placements and record their objectives",
    )
    p.add_argument(
        "--laws",
        metavar="L1,L2",
        help="also compare these learning laws on the best method's trials: pd, gradient, "
        "norm-optimal (one figure and one table in the report; default: none)",
    )
    _add_force(p)
    p.add_argument(
        "--quiet", action="store_true",
        help="no stage or progress lines on stderr (a stage's or IPOPT's 'still running' "
        "line); print only the summary"
    )
    _add_scope(p)


#: What the background process of ``rcopt design`` imports while the main process starts.
_DESIGN_PRELOAD = ("rcopt.certificate", "rcopt.report_figures", "matplotlib.figure",
                   "matplotlib.backends.backend_agg")


def _cmd_design(args: argparse.Namespace) -> int:
    from rcopt._background import Worker

    # the stability stage and some figures run in one background process, beside the rest
    # (it starts first, so that its imports pass while the file is read and checked);
    # leaving the block (done, an error, Ctrl-C) ends it
    with Worker(preload=_DESIGN_PRELOAD) as worker:
        return _design_with(args, worker)


def _design_with(args: argparse.Namespace, worker: Worker) -> int:
    methods = _parse_methods(args.methods)
    spec = _load(args)
    _require_scope(spec, args.scope)
    laws = None
    if args.laws is not None:  # a bad list is refused before any work
        from rcopt.law_comparison import parse_laws

        laws = parse_laws(args.laws)
    from rcopt.report import default_report_dir

    out = default_report_dir(spec.task.name) if args.out is None else args.out
    _check_out(out, force=args.force)
    _preflight(spec, "design")
    from rcopt.pipeline import design
    from rcopt.report import write_report
    from rcopt.report_figures import render_figures

    def stage(line: str) -> None:
        _interrupt.raise_if_interrupted()  # one a native library swallowed stops the run here
        if not args.quiet:
            print(line, file=sys.stderr, flush=True)

    figures: list[RenderedFigure] = []
    drawn_s = [0.0]

    def draw(so_far: DesignResult) -> None:  # the figures, while the certificate is computed
        stage("[report] ... (the figures, beside the stability stage)")
        t0 = time.perf_counter()
        figures.extend(render_figures(so_far, worker=worker))
        drawn_s[0] = time.perf_counter() - t0

    beat: list[Heartbeat] = []  # the running stage's "still running" line (one at a time)

    def on_event(event: StageEvent) -> None:
        while beat:
            beat.pop().__exit__(None, None, None)
        stage(event.line())
        # the reference stage has IPOPT's own heartbeat (rcopt.trajectory)
        if event.state == "start" and event.stage != "reference" and not args.quiet:
            label = event.stage if event.method is None else f"{event.stage} {event.method}"
            beat.append(Heartbeat(f"[{label}] ... still running", "",
                                  DESIGN_HEARTBEAT_S).__enter__())

    try:
        result = design(
            spec,
            methods=methods,
            placement=args.placement,
            iterations=args.iterations,
            codegen=not args.no_codegen,
            compare_placements=args.compare_placements,
            scope=args.scope,
            robustness=True,
            laws=laws,
            progress=on_event,
            worker=worker,
            while_certifying=draw,
            **({"heartbeat_s": None} if args.quiet else {}),
        )
    finally:
        while beat:
            beat.pop().__exit__(None, None, None)
    t0 = time.perf_counter()
    if not figures:
        stage("[report] ...")
    folder = write_report(result, out, force=args.force, worker=worker, figures=figures or None)
    stage(f"[report] done in {time.perf_counter() - t0:.2f} s"
          + ("" if not figures else f" (and {drawn_s[0]:.2f} s before, drawing the figures "
             "while the certificate was computed)"))
    print(result.summary())
    print(folder)
    return 0 if result.success else 1


def _add_codegen(p: argparse.ArgumentParser) -> None:
    _add_task(p)
    p.add_argument("--out", required=True, metavar="DIR", help="the package folder to write")
    p.add_argument(
        "--iterations",
        type=_count(),
        metavar="N",
        help="compile in the u_l of trial N of the ILC run (default: [ilc].iterations)",
    )
    _add_force(p)
    p.add_argument("--quiet", action="store_true",
                   help="no 'still running' line on stderr during long work; stdout is the same")


def _cmd_codegen(args: argparse.Namespace) -> int:
    spec = _load(args)
    _check_out(args.out, force=args.force)
    _preflight(spec, "codegen")
    from rcopt.codegen import check_example, require_compiler, write_package

    require_compiler()
    every = None if args.quiet else DESIGN_HEARTBEAT_S
    with Heartbeat("rcopt codegen: ... still running", " (the learning trials, the C package "
                   "and its compilation)", every):
        result = write_package(spec, args.out, iterations=args.iterations, force=args.force)
    _interrupt.raise_if_interrupted()
    print(result.summary())
    with Heartbeat("rcopt codegen: ... still running", " (the C example against Python)", every):
        rel_sampled, rel_continuous = check_example(result)
    _interrupt.raise_if_interrupted()
    print(f"C example: sampled-data trial agrees with the Python loop to {rel_sampled:.2g}, "
          f"--continuous with rcopt simulate to {rel_continuous:.2g} relative")
    return 0 if max(rel_sampled, rel_continuous) <= 1e-9 else 1


def _add_sweep(p: argparse.ArgumentParser) -> None:
    _add_task(p)
    p.add_argument("--samples", type=_count(), required=True, metavar="N",
                   help="quasi-random samples of the file's [uncertainty] set")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running Dask scheduler (tcp://host:8786); default: a local cluster")
    p.add_argument("--workers", type=_count(), metavar="K",
                   help="local worker processes (default: one per core)")
    p.add_argument("--iterations", type=_count(), metavar="N",
                   help="trials per sample (default: [ilc].iterations)")
    p.add_argument("--out", metavar="DIR",
                   help="the study folder (default: sweep-<task>); a rerun resumes it")
    p.add_argument("--search-starts", type=_count(0), metavar="K", default=1,
                   help="worst samples the worst-case search starts from (default 1; 0: no "
                        "search)")
    p.add_argument("--search-rounds", type=_count(0), metavar="R", default=3,
                   help="pattern-search rounds from each start, 2 d evaluations each "
                        "(default 3; 0: no search)")
    p.add_argument("--force", action="store_true", help="discard an earlier study in --out")
    p.add_argument("--quiet", action="store_true",
                   help="no progress lines on stderr (the cluster's start, samples and search "
                        "evaluations done, rate, time left); stdout is the same")


def _cmd_sweep(args: argparse.Namespace) -> int:
    from rcopt.sweep import SweepSettings, require_set, run_sweep, write_sweep_outputs

    if args.workers is not None and args.scheduler is not None:
        raise InputError(
            f"--workers {args.workers} with --scheduler {args.scheduler}: the scheduler's own "
            "workers run the study; expected --workers only for the local cluster (without "
            "--scheduler)."
        )
    spec = _load(args)
    require_set(spec)
    out = f"sweep-{spec.task.name}" if args.out is None else args.out  # --out '' is refused
    _check_study_out(out)
    _preflight(spec, "simulate")  # every sample is a simulation of the file's loop
    settings = SweepSettings(samples=args.samples, iterations=args.iterations,
                             workers=args.workers, scheduler=args.scheduler,
                             worst_starts=args.search_starts, search_rounds=args.search_rounds,
                             progress=not args.quiet)
    result = run_sweep(spec, out, settings, force=args.force)
    _interrupt.raise_if_interrupted()
    doc = write_sweep_outputs(result)
    c = doc["convergence"]
    print(f"{doc['task']}: {c['converged']} of {doc['samples']} samples converged "
          f"(probability {c['probability']:.3f}, 95 % CI [{c['ci95'][0]:.3f}, "
          f"{c['ci95'][1]:.3f}]); {result.computed} computed now; {result.out}")
    cert = doc.get("certificate") or {}
    if cert:
        print(f"certificate for the set's masses, inertias and payload: {cert['verdict']}"
              + ("" if cert.get("certified") or not cert.get("reason")
                 else f" ({' '.join(str(cert['reason']).split())})"))
    if cert.get("flag"):
        print(f"ATTENTION: {cert['flag']}", file=sys.stderr)
    return 0 if c["converged"] == doc["samples"] else 1


#: Subcommands: name -> (help, argument adder, handler). Later capabilities add theirs here.
_COMMANDS: dict[
    str,
    tuple[str, Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]],
] = {
    "tasks": ("list the shipped problem files", lambda p: None, _cmd_tasks),
    "check": (
        "load and validate a problem file, including what the other commands would refuse, and "
        "print a summary",
        _add_task,
        _cmd_check,
    ),
    "simulate": (
        "run the repetitive controller trial after trial on the true plant",
        _add_simulate,
        _cmd_simulate,
    ),
    "verify": (
        "certify the design: error-system LMIs (Clarabel, re-checked in numpy) and ILC convergence",
        _add_verify,
        _cmd_verify,
    ),
    "design": (
        "design the references, run the learning trials, certify, generate C and write a report",
        _add_design,
        _cmd_design,
    ),
    "codegen": (
        "generate the C99 controller package (controller step, tables, learning update, example)",
        _add_codegen,
        _cmd_codegen,
    ),
    "sweep": (
        "sample the [uncertainty] set on Dask, search the worst case and write a report",
        _add_sweep,
        _cmd_sweep,
    ),
}

_EPILOG = (
    "exit codes: 0 done and the goal met, 1 done but not converged / not certified, "
    "2 bad input (one line on stderr), 130/143 interrupted (SIGINT/SIGTERM)"
)


class _Parser(argparse.ArgumentParser):
    """argparse's parser with its errors in one line, as rcopt's own: ``rcopt sweep: error:
    --samples = 'x'; expected a whole number >= 1.`` (argparse prints its usage first, three
    lines and more, and then the error), exit code 2; an unknown flag is reported by the
    subcommand it was given to."""

    #: The subcommands' parsers, by name (set on the top-level parser by build_parser).
    commands: dict[str, argparse.ArgumentParser]

    def parse_args(self, args=None, namespace=None):  # noqa: ANN001, ANN201 - argparse's
        ns, extras = self.parse_known_args(args, namespace)
        if extras:
            commands = getattr(self, "commands", {})
            parser = commands.get(getattr(ns, "command", None) or "", self)
            parser.error(f"unrecognized arguments: {' '.join(extras)}")
        return ns

    def error(self, message: str) -> NoReturn:
        flag, sep, rest = message.partition(": ")
        if sep and flag.startswith("argument "):  # "argument --samples: = 'x'; expected ..."
            flag = flag.removeprefix("argument ")
            value, paren, choices = rest.removeprefix("invalid choice: ").partition(
                " (choose from ")
            if rest.startswith("invalid choice: ") and paren:
                choices = choices.removesuffix(")")
                message = (f"{value} is not a command; expected one of {choices}." if
                           flag == "COMMAND" else f"{flag} = {value}; expected one of {choices}.")
            else:
                message = f"{flag} {rest}" if rest.startswith("= ") else f"{flag}: {rest}"
        else:  # the required flags, a flag it does not know: --help lists them
            message += f"; see `{self.prog} --help`."
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``rcopt`` with every subcommand."""
    parser = _Parser(
        prog="rcopt",
        description=(
            "Design, verify and deploy repetitive (iterative learning) control of robot "
            "manipulators."
        ),
        epilog=_EPILOG,
    )
    parser.commands = {}
    parser.add_argument("--version", action="version", version=f"rcopt {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the full traceback of an error")
    # --debug after the subcommand too; SUPPRESS keeps it from resetting the one given before.
    common = _Parser(add_help=False)
    common.add_argument(
        "--debug",
        action="store_true",
        default=argparse.SUPPRESS,
        help="show the full traceback of an error",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (help_text, add_args, handler) in _COMMANDS.items():
        p = sub.add_parser(
            name,
            help=help_text,
            description=help_text[0].upper() + help_text[1:] + ".",
            parents=[common],
            epilog=_EPILOG,
        )
        add_args(p)
        p.set_defaults(handler=handler)
        parser.commands[name] = p
    return parser


def _say(line: str) -> None:
    """One line on stderr, even when stderr is gone."""
    try:
        print(line, file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


def _warning_line(command: str, default: Callable[..., None]) -> Callable[..., None]:
    """``warnings.showwarning`` for the CLI: rcopt's own warnings as one line,
    ``rcopt <command>: warning: <message>`` (the ``rcopt.module:`` prefix dropped; no source
    file and line: the message says what to do), anything else as Python shows it."""
    own = os.path.dirname(os.path.abspath(__file__)) + os.sep

    def show(message, category, filename, lineno, file=None, line=None):  # noqa: ANN001, ANN202
        if not os.path.abspath(str(filename)).startswith(own):
            return default(message, category, filename, lineno, file, line)
        text = " ".join(str(message).split())
        head, sep, rest = text.partition(": ")
        if sep and (head == "rcopt" or head.startswith("rcopt.")) and " " not in head:
            text = rest
        _say(f"rcopt {command}: warning: {text}")
        return None

    return show


def _silence_stdout() -> None:
    """After a broken pipe (``rcopt check ... | head -1``), let the exit flush nowhere."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``rcopt`` with ``argv`` (default: ``sys.argv[1:]``) and return the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # --help, --version (0) or a bad flag (2, its one line printed)
        return stop.code if isinstance(stop.code, int) else 2
    if getattr(args, "handler", None) is None:
        parser.print_help()
        return 2
    restore = _interrupt.install()
    stderr = sys.stderr
    sys.stderr = _InterruptWarningFilter(stderr)
    try:
        with warnings.catch_warnings():
            if not args.debug:
                warnings.showwarning = _warning_line(args.command, warnings.showwarning)
            return _run(args)
    finally:
        sys.stderr.close_filter()
        sys.stderr = stderr
        restore()


class _InterruptWarningFilter:
    """sys.stderr without CasADi's own report of an interrupt inside IPOPT.

    CasADi writes ``CasADi - <time> WARNING("KeyboardInterruptException") [...]`` to
    ``sys.stderr`` (in pieces) when Ctrl-C reaches it inside a solver, before rcopt's own line
    "interrupted"; an interrupt is to end with that one line. Text is passed on a line at a
    time (or at ``\r``, for progress bars), and on :meth:`flush` unless it is the start of a
    CasADi message still being written; nothing else is dropped.
    """

    _DROP = 'WARNING("KeyboardInterruptException")'

    def __init__(self, stream) -> None:  # noqa: ANN001 - any text stream
        self._stream = stream
        self._buf = ""

    def write(self, text: str) -> int:
        self._buf += text
        cut = max(self._buf.rfind("\n"), self._buf.rfind("\r"))
        if cut >= 0:
            head, self._buf = self._buf[: cut + 1], self._buf[cut + 1 :]
            self._stream.write(
                "".join(x for x in head.splitlines(keepends=True) if self._DROP not in x)
            )
        return len(text)

    def flush(self) -> None:
        if self._buf and not self._buf.startswith("CasADi - "):
            self._stream.write(self._buf)
            self._buf = ""
        self._stream.flush()

    def close_filter(self) -> None:
        """Pass on what is left (a partial line included, unless it is the dropped warning)."""
        if self._buf and self._DROP not in self._buf:
            self._stream.write(self._buf)
        self._buf = ""
        self._stream.flush()

    def __getattr__(self, name: str):  # noqa: ANN204 - fileno, isatty, encoding, ...
        return getattr(self._stream, name)


def _interrupted(args: argparse.Namespace, signum: int | None) -> int:
    import signal

    signum = signal.SIGINT if signum is None else signum
    _say(f"rcopt {args.command}: interrupted ({signal.Signals(signum).name})")
    return _interrupt.exit_code(signum)


def _run(args: argparse.Namespace) -> int:
    try:
        code = int(args.handler(args))
        sys.stdout.flush()
    except KeyboardInterrupt as err:
        return _interrupted(args, getattr(err, "signum", None) or _interrupt.pending())
    except BrokenPipeError:
        _silence_stdout()
        return 141  # 128 + SIGPIPE, as a shell reports a process ended by a broken pipe
    except BaseException as err:
        # A native library (CasADi, IPOPT) may turn an interrupt into its own error
        # (NonIpopt_Exception_Thrown, SystemError, NotImplementedError): it is the interrupt.
        if _interrupt.pending() is not None:
            return _interrupted(args, _interrupt.pending())
        if not isinstance(err, RcoptError) or args.debug:
            raise
        message = _out_message(err) if isinstance(err, OutputExistsError) else str(err)
        _say(f"rcopt {args.command}: error: {' '.join(message.split())}")
        return 2
    if _interrupt.pending() is not None:  # swallowed somewhere: never exit 0 after Ctrl-C
        return _interrupted(args, _interrupt.pending())
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
