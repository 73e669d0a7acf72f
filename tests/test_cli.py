"""Tests of the `rcopt` command line as a user meets it: startup, flags, exit codes, output
folders refused before any work, what `rcopt check` refuses, broken pipes and interrupts.

The interrupt tests run real commands in a subprocess and send SIGINT or SIGTERM when a stage
line appears on stderr; the longer ones are marked slow.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from helpers import SMALL, painting_variant

import rcopt
from rcopt import cli
from rcopt._output import MARKER

ROOT = Path(__file__).resolve().parents[1]


def _env() -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    env.pop("PYTHONWARNINGS", None)
    return env


def _forbid(monkeypatch, *targets: str) -> None:
    """Make the long work of a command fail loudly, to prove a refusal came before it."""

    def boom(*args, **kwargs):
        raise AssertionError("the long work started before the refusal")

    for target in targets:
        module, name = target.rsplit(".", 1)
        monkeypatch.setattr(importlib.import_module(module), name, boom)


HEAVY = (
    "rcopt.simulation.simulate",
    "rcopt.certificate.certify_problem",
    "rcopt.pipeline.design",
    "rcopt.codegen.write_package",
)


# --------------------------------------------------------------------------------------------
# Startup and the public face
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("flag", ["--help", "--version"])
def test_help_and_version_import_no_numerical_stack(flag):
    code = (
        "import sys\n"
        "from rcopt.cli import main\n"
        "try:\n"
        f"    main([{flag!r}])\n"
        "except SystemExit:\n"
        "    pass\n"
        "heavy = sorted(m for m in ('casadi', 'numpy', 'scipy', 'cvxpy', 'matplotlib') "
        "if m in sys.modules)\n"
        "print('HEAVY', heavy, file=sys.stderr)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=_env(), timeout=60)
    assert "HEAVY []" in proc.stderr, proc.stderr
    if flag == "--version":
        assert proc.stdout.strip() == f"rcopt {rcopt.__version__}"


def test_public_face():
    from rcopt import ProblemSpec, ReferenceDesign, design_reference, load_problem
    from rcopt.problem import ProblemSpec as P
    from rcopt.trajectory import ReferenceDesign as R
    from rcopt.trajectory import design_reference as d

    assert (ProblemSpec, ReferenceDesign, design_reference) == (P, R, d)
    assert load_problem is importlib.import_module("rcopt.problem").load_problem
    internals = ("SymbolicTrajectory", "interpolate_symbolic", "ClosedLoopRollout",
                 "observer_a_error_bound", "ErrorSystem")
    for name in internals:
        assert name not in rcopt.__all__
    from rcopt.observer import observer_a_error_bound  # noqa: F401  still in their modules
    from rcopt.simulation import ClosedLoopRollout  # noqa: F401
    from rcopt.splines import SymbolicTrajectory, interpolate_symbolic  # noqa: F401
    from rcopt.stability import ErrorSystem  # noqa: F401

    for name in rcopt.__all__:  # every public name resolves to a real object
        assert getattr(rcopt, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        rcopt.nope  # noqa: B018
    assert rcopt._version.__version__ == rcopt.__version__


def test_rcopt_doctests():
    import doctest

    from rcopt import _output, preflight

    for module in (rcopt, _output, preflight):
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert result.attempted > 0 and result.failed == 0, module.__name__


def test_debug_before_or_after_the_subcommand():
    parser = cli.build_parser()
    assert parser.parse_args(["check", "--task", "x", "--debug"]).debug is True
    assert parser.parse_args(["--debug", "check", "--task", "x"]).debug is True
    assert parser.parse_args(["check", "--task", "x"]).debug is False
    assert parser.parse_args(["design", "--task", "x", "--quiet"]).quiet is True
    assert parser.parse_args(["simulate", "--task", "x", "--force"]).force is True


def test_debug_after_the_subcommand_shows_the_traceback(tmp_path):
    with pytest.raises(rcopt.ProblemFileError):
        cli.main(["check", "--task", str(tmp_path / "missing.toml"), "--debug"])


# --------------------------------------------------------------------------------------------
# Output folders: refused before any work, exit 2, one line
# --------------------------------------------------------------------------------------------


def _bad_out(kind: str, tmp_path: Path, monkeypatch) -> tuple[str, list[str]]:
    if kind == "under a file":
        (tmp_path / "f").write_text("x")
        return str(tmp_path / "f" / "sub"), []
    if kind == "current folder":
        here = tmp_path / "here"
        here.mkdir()
        (here / MARKER).write_text("")
        monkeypatch.chdir(here)
        return ".", ["--force"]
    if kind == "not written by rcopt":
        (tmp_path / "d" / "src").mkdir(parents=True)
        (tmp_path / "d" / "src" / "thesis.tex").write_text("years of work")
        return str(tmp_path / "d"), ["--force"]
    if kind == "not empty":
        (tmp_path / "d").mkdir()
        (tmp_path / "d" / MARKER).write_text("")
        return str(tmp_path / "d"), []
    assert kind == "unwritable"
    probe = Path("/sys") / f".rcopt-probe-{os.getpid()}"
    try:
        probe.mkdir()
    except OSError:
        return f"/sys/rcopt-test-{os.getpid()}/out", []
    probe.rmdir()
    pytest.skip("/sys is writable here")


@pytest.mark.parametrize("command", ["simulate", "verify", "design", "codegen"])
@pytest.mark.parametrize(
    "kind", ["under a file", "current folder", "not written by rcopt", "not empty", "unwritable"]
)
def test_a_bad_out_is_refused_before_any_work(command, kind, tmp_path, monkeypatch, capsys):
    _forbid(monkeypatch, *HEAVY)
    monkeypatch.setattr("rcopt.codegen.require_compiler", lambda: "cc")
    out, extra = _bad_out(kind, tmp_path, monkeypatch)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    code = cli.main([command, "--task", "painting", "--out", out, *extra])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith(f"rcopt {command}: error: --out ")
    assert ("--force" in err) == (kind == "not empty")  # the advice fits the case
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing made or left


#: A three-link arm on a short joint-space reference: simulate and codegen take it; the
#: certificate (verify, design) covers two-link arms only.
THREE_LINKS = """
[task]
name = "three_link"
description = "A three-link arm on a joint-space reference"

[robot]
masses = [5.0, 3.0, 1.0]
lengths = [1.0, 1.0, 0.5]
com = [0.5, 0.5, 0.25]
inertias = [0.5, 0.3, 0.05]
gravity = 9.81

[joint_path]
waypoints_rad = [[0.0, 0.5, 0.0], [0.4, 0.9, -0.3]]
segment_durations_s = [0.5]

[controller]
Kp = 100.0
Kd = 20.0

[observer]
form = "A"
gain = 40.0

[ilc]
kp = 100.0
kd = 20.0
Delta_s = 0.001
iterations = 2

[simulation]
sample_time_s = 0.001
"""


def test_simulate_has_force_and_replaces_only_its_own_folder(tmp_path, capsys):
    task = tmp_path / "three.toml"
    task.write_text(THREE_LINKS)
    out = tmp_path / "sim"
    args = ["simulate", "--task", str(task), "--no-progress", "--out", str(out)]
    # two trials do not reach [ilc].converged_ratio (exit 1); the outputs are written all the same
    assert cli.main(args) == 1
    first = json.loads((out / "metrics.json").read_text())["rms_rad"]
    assert (out / MARKER).is_file()
    assert cli.main(args) == 2
    assert "Use --force" in capsys.readouterr().err
    assert cli.main([*args, "--force"]) == 1
    assert json.loads((out / "metrics.json").read_text())["rms_rad"] == first  # the same run
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sim", "three.toml"]


@pytest.mark.parametrize("iterations", [1, 2])
def test_simulate_prints_each_trial_it_ran_once(tmp_path, capsys, iterations):
    """One trial: one RMS line, no 'trial 1' twice and no last/first ratio of a trial with
    itself; two trials: the first and the last, with their ratio."""
    task = tmp_path / "three.toml"
    task.write_text(THREE_LINKS)
    args = ["simulate", "--task", str(task), "--no-progress", "--iterations", str(iterations)]
    # exit 1 as rcopt design's verdict when the last trial is above [ilc].converged_ratio of the
    # first (1.55 here); one trial is not judged
    assert cli.main(args) == (0 if iterations == 1 else 1)
    captured = capsys.readouterr()
    assert ("learning NOT converged" in captured.err) is (iterations > 1)
    assert ("[ilc].converged_ratio = 0.1" in captured.err) is (iterations > 1)
    out = captured.out.splitlines()
    rms = [line for line in out if line.startswith("RMS error trial")]
    assert [line.split(":")[0] for line in rms] == [
        f"RMS error trial {i}" for i in dict.fromkeys([1, iterations])]
    assert any("ratio" in line for line in rms) is (iterations > 1)
    assert out[0].startswith(f"task three_link: {iterations} trial{'s' * (iterations > 1)} of ")


# --------------------------------------------------------------------------------------------
# Exit codes agree with the verdict
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class _FakeDesign:
    converged: bool
    certified: bool

    @property
    def success(self) -> bool:
        return self.converged and self.certified

    def summary(self) -> str:
        return f"learning {'converged' if self.converged else 'NOT converged'}"


@pytest.mark.parametrize(
    "converged, certified, code", [(True, True, 0), (False, True, 1), (True, False, 1)]
)
def test_design_exit_code_agrees_with_the_verdict(converged, certified, code, tmp_path,
                                                  monkeypatch, capsys):
    import rcopt.pipeline
    import rcopt.report

    calls, heartbeats = [], []

    def fake_design(spec, *, progress, **kwargs):
        progress(rcopt.pipeline.StageEvent(stage="model", method=None, state="start"))
        calls.append(spec.task.name)
        heartbeats.append(kwargs.get("heartbeat_s", "default"))
        return _FakeDesign(converged, certified)

    monkeypatch.setattr(rcopt.pipeline, "design", fake_design)
    monkeypatch.setattr(rcopt.report, "write_report",
                        lambda result, out, force, worker, figures: Path(out))
    out = tmp_path / "r"
    assert cli.main(["design", "--task", "painting", "--out", str(out)]) == code
    captured = capsys.readouterr()
    assert calls == ["painting"]
    assert ("NOT converged" in captured.out) == (not converged)
    assert "[model] ..." in captured.err and "[report] done" in captured.err
    assert cli.main(["design", "--task", "painting", "--out", str(out), "--quiet"]) == code
    captured = capsys.readouterr()
    assert captured.err == "" and captured.out.strip().splitlines()[-1] == str(out)
    # --quiet silences the IPOPT heartbeat too (rcopt.trajectory.design_reference)
    assert heartbeats == ["default", None]


# --------------------------------------------------------------------------------------------
# rcopt check refuses what the other commands would refuse
# --------------------------------------------------------------------------------------------


def _malformed(tmp_path: Path, name: str) -> Path:
    painting = (ROOT / "rcopt" / "problems" / "painting.toml").read_text()
    edits = {
        # a waypoint 2.67 m from the base of a 2 m arm
        "far": ("[0.9, 0.4],", "[2.6, 0.6],"),
        # the rational spline cannot be placed by the design NLP; simulate and verify do not care
        # K h = 2: stable for the simulation's RK4, too fast for the generated Euler step
        "observer_gain": ("gain = [40.0, 40.0]", "gain = [2000.0, 2000.0]"),
        "rational_optimized": (
            'methods = ["cubic", "improved", "quintic"]\nplacement = "nonuniform"',
            'methods = ["cubic", "rational"]\nplacement = "optimized"',
        ),
    }
    path = tmp_path / f"{name}.toml"
    if name == "three_links":
        path.write_text(THREE_LINKS)
        return path
    old, new = edits[name]
    assert old in painting, old
    path.write_text(painting.replace(old, new, 1))
    return path


def test_check_refuses_an_unreachable_waypoint_as_the_others_do(tmp_path, monkeypatch, capsys):
    path = _malformed(tmp_path, "far")
    assert cli.main(["check", "--task", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "[path].waypoints 1 = (2.6, 0.6)" in err and "reach" in err
    _forbid(monkeypatch, *HEAVY)
    monkeypatch.setattr("rcopt.codegen.require_compiler", lambda: "cc")
    for command in ("simulate", "design", "codegen"):
        extra = ["--out", str(tmp_path / "c")] if command == "codegen" else []
        assert cli.main([command, "--task", str(path), *extra]) == 2
        again = capsys.readouterr().err
        assert again.split("error: ", 1)[1] == err.split("error: ", 1)[1]  # the same reason


@pytest.mark.parametrize(
    "name, refused, accepted",
    [
        ("three_links", ("verify", "design"), ("simulate", "codegen")),
        ("rational_optimized", ("design",), ("simulate", "verify", "codegen")),
        ("observer_gain", ("codegen",), ("simulate", "verify", "design")),
    ],
)
def test_check_names_the_commands_that_refuse_a_limit(name, refused, accepted, tmp_path,
                                                       monkeypatch, capsys):
    path = _malformed(tmp_path, name)
    assert cli.main(["check", "--task", str(path)]) == 1
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"{path}: valid for {', '.join(accepted)}; refused by {', '.join(refused)}"
    assert out[-1].startswith(f"refused by {', '.join(refused)}: {path}: ")
    _forbid(monkeypatch, *HEAVY)
    monkeypatch.setattr("rcopt.codegen.require_compiler", lambda: "cc")
    for command in refused:  # refused at once, with the reason check gave
        extra = ["--out", str(tmp_path / "c")] if command == "codegen" else []
        assert cli.main([command, "--task", str(path), *extra]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.split("error: ", 1)[1].strip() in out[-1]


def test_every_shipped_problem_passes_preflight():
    from rcopt.preflight import COMMANDS, preflight, preflight_problems
    from rcopt.problem import list_problems, load_problem

    for _, path in list_problems():
        # ur5_painting too: verify certifies a URDF arm over its joint box, design runs it
        assert preflight_problems(load_problem(path)) == [], path.name
    spec = load_problem(path)  # a three-link arm: the certificate's commands refuse it
    spec = dataclasses.replace(spec, robot=dataclasses.replace(spec.robot, masses=(1.0,) * 3))
    with pytest.raises(rcopt.InputError, match="3 joints; expected 2"):
        preflight(spec, "verify")
    assert set(COMMANDS) == {"simulate", "verify", "codegen", "design"}
    with pytest.raises(rcopt.InputError, match="expected one of"):
        preflight(spec, "tasks")


def test_verify_preflight_runs_only_the_checks_of_verify(monkeypatch):
    """rcopt verify designs no reference: that check is for simulate, codegen and design."""
    from rcopt.preflight import preflight
    from rcopt.problem import load_problem, resolve_task

    spec = load_problem(resolve_task("painting"))
    _forbid(monkeypatch, "rcopt.trajectory.design_reference", "rcopt.trajectory.reference_for")
    preflight(spec, "verify")
    with pytest.raises(AssertionError, match="long work started"):
        preflight(spec, "design")


# --------------------------------------------------------------------------------------------
# Broken pipes and interrupts
# --------------------------------------------------------------------------------------------


def test_a_closed_pipe_ends_without_a_traceback():
    proc = subprocess.Popen(
        [sys.executable, "-m", "rcopt", "check", "--task", "painting"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env(),
    )
    proc.stdout.close()  # as `| head -0` would: every write fails with EPIPE
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141, err
    assert "Traceback" not in err and "BrokenPipeError" not in err


def test_head_1_ends_without_a_traceback():
    proc = subprocess.run(
        f"{sys.executable} -m rcopt check --task painting | head -1",
        shell=True, capture_output=True, text=True, env=_env(), timeout=60,
    )
    assert proc.stdout.strip().endswith("painting.toml: valid")
    assert "Traceback" not in proc.stderr


def _interrupt_at(tmp_path: Path, argv: list[str], stage: str | None, sig: int,
                  delay_s: float = 0.0) -> tuple[int, str]:
    """Run ``python -m rcopt argv``; send ``sig`` ``delay_s`` after the stderr line that starts
    with ``stage`` (or ``delay_s`` after the start). Returns the exit code and all of stderr."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "rcopt", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, env=_env(), cwd=tmp_path,
    )
    seen = []
    if stage is None:
        import time

        time.sleep(delay_s)
    else:
        for line in proc.stderr:
            seen.append(line)
            if line.startswith(stage):
                break
        else:
            proc.wait(timeout=60)
            raise AssertionError(f"no stage line {stage!r} in:\n{''.join(seen)}")
        if delay_s:
            import time

            time.sleep(delay_s)
    proc.send_signal(sig)
    rest = proc.stderr.read()
    proc.stdout.read()
    code = proc.wait(timeout=120)
    assert _workers_of(proc.pid) == [], "a background worker outlived the interrupted command"
    return code, "".join(seen) + rest


def _workers_of(pid: int) -> list[int]:
    """Live background workers (rcopt._background) started by process ``pid``."""
    found = []
    for entry in Path("/proc").glob("[0-9]*"):
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
            started_by = (entry / "environ").read_bytes().split(b"\0")
        except OSError:
            continue
        if (len(argv) > 2 and b"PR_SET_PDEATHSIG" in argv[2] and state != "Z"
                and f"RCOPT_WORKER_PARENT={pid}".encode() in started_by):
            found.append(int(entry.name))
    return found


def _assert_clean(code: int, err: str, sig: int, command: str, folder: Path) -> None:
    assert code == 128 + sig, err
    assert "Traceback" not in err and "SolverError" not in err and "failed" not in err, err
    assert "WARNING(" not in err, err  # no second line from CasADi's solver interface
    name = signal.Signals(sig).name
    assert err.rstrip().splitlines()[-1] == f"rcopt {command}: interrupted ({name})", err
    leftovers = [p.name for p in folder.iterdir() if p.name.startswith(".")]
    assert leftovers == [], leftovers  # no hidden temporary folder


DESIGN = ["design", "--task", "small.toml", "--methods", "cubic", "--iterations", "3",
          "--out", "out"]

FAST_STAGES = [
    ("[reference cubic] ...", signal.SIGINT, 0.3),  # building the NLP / IPOPT
    ("[simulation cubic] ...", signal.SIGTERM, 0.2),  # the compiled CasADi rollout
    ("[stability] ...", signal.SIGINT, 1.0),  # cvxpy / Clarabel
    ("[report] ...", signal.SIGTERM, 1.0),  # figures, while the temporary folder exists
]
SLOW_STAGES = [
    ("[reference cubic] ...", signal.SIGTERM, 0.8),
    ("[simulation cubic] ...", signal.SIGINT, 0.1),
    ("[stability] ...", signal.SIGTERM, 2.0),
    ("[codegen] ...", signal.SIGINT, 0.2),
    ("[codegen] ...", signal.SIGTERM, 0.5),
    ("[report] ...", signal.SIGINT, 0.1),
    ("[report] ...", signal.SIGINT, 1.5),
]


def _interrupt_design(tmp_path, stage, sig, delay, extra=()):
    painting_variant(tmp_path, SMALL, name="small.toml")
    argv = [*DESIGN, *extra]
    code, err = _interrupt_at(tmp_path, argv, stage, sig, delay)
    _assert_clean(code, err, sig, "design", tmp_path)
    assert not (tmp_path / "out").exists()  # never a half-written report


@pytest.mark.parametrize("stage, sig, delay", FAST_STAGES)
def test_interrupting_a_design_is_clean(tmp_path, stage, sig, delay):
    extra = ("--no-codegen",) if stage.startswith("[report]") else ()
    _interrupt_design(tmp_path, stage, sig, delay, extra)


@pytest.mark.slow
@pytest.mark.parametrize("stage, sig, delay", SLOW_STAGES)
def test_interrupting_a_design_anywhere_is_clean(tmp_path, stage, sig, delay):
    _interrupt_design(tmp_path, stage, sig, delay)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupting_the_optimized_placement_nlp_is_not_a_solver_failure(tmp_path, sig):
    _interrupt_design(tmp_path, "[reference cubic] ...", sig, 1.2, ("--placement", "optimized"))


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.5, 2.0, 4.0, 6.0])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("command", ["codegen", "simulate"])
def test_interrupting_codegen_and_simulate_is_clean(tmp_path, command, delay, sig):
    (tmp_path / "three.toml").write_text(THREE_LINKS)
    # far more trials than can finish before the signal: import, build, compile, trials
    argv = [command, "--task", "three.toml", "--iterations", "20000", "--out", "out"]
    code, err = _interrupt_at(tmp_path, argv, None, sig, delay)
    _assert_clean(code, err, sig, command, tmp_path)
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------------------------
# Packaging: a plain (non-editable) install has the problem files and the templates
# --------------------------------------------------------------------------------------------


def test_package_data_is_configured():
    """Fast check of pyproject.toml: discovery of subpackages, the data globs."""
    import tomllib

    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert conf["packages"]["find"]["include"] == ["rcopt", "rcopt.*"]
    data = conf["package-data"]
    assert "problems/*.toml" in data["rcopt"] and "py.typed" in data["rcopt"]
    assert "templates/*.in" in data["rcopt.codegen"]
    import fnmatch

    for f in (ROOT / "rcopt" / "problems").rglob("*"):
        if f.is_file():  # problem files and robot files (URDF)
            rel = f.relative_to(ROOT / "rcopt").as_posix()
            assert any(fnmatch.fnmatch(rel, g) for g in data["rcopt"]), rel


def test_the_wheel_holds_the_problem_files_and_templates(tmp_path):
    """Builds the wheel as ``pip install <checkout>`` does (about 15 s), from a copy of the
    checkout so that no build/ folder is left in it."""
    import shutil

    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache", "runs"))
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path),
         str(src)],
        capture_output=True, text=True, timeout=600, env=dict(os.environ, PIP_NO_INPUT="1"),
    )
    assert proc.returncode == 0, proc.stderr
    (wheel,) = tmp_path.glob("rcopt-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = [f for f in (src / "rcopt" / "problems").rglob("*") if f.is_file()]
    assert len(shipped) >= 6
    for f in shipped:  # problem files and robot files
        assert f.relative_to(src).as_posix() in names
    assert "rcopt/py.typed" in names and "rcopt/_version.py" in names
    for template in (src / "rcopt").rglob("templates/*.in"):
        assert template.relative_to(src).as_posix() in names
    for package in (src / "rcopt").rglob("__init__.py"):
        assert package.relative_to(src).as_posix() in names  # every subpackage ships


def test_casadi_interrupt_warning_is_dropped_and_nothing_else():
    """CasADi reports an interrupt inside IPOPT on sys.stderr, in pieces, before rcopt's line."""
    import io

    from rcopt.cli import _InterruptWarningFilter

    out = io.StringIO()
    f = _InterruptWarningFilter(out)
    f.write("[reference cubic] ...\n")
    for piece in ("CasADi - 2026-12-16 16:21:00 WARNING(\"", "KeyboardInterruptException",
                  "\") [.../ipopt_nlp.cpp:132]", "\n"):
        f.write(piece)
        f.flush()  # a flush in the middle of CasADi's message does not let half of it out
    f.write("CasADi - 2026-12-16 16:21:01 WARNING(\"something else\") [x]\n")
    f.write("progress 50 %\r")
    f.write("rcopt design: interrupted (SIGINT)")
    f.flush()
    f.write("partial")
    f.close_filter()
    assert out.getvalue() == (
        "[reference cubic] ...\n"
        'CasADi - 2026-12-16 16:21:01 WARNING("something else") [x]\n'
        "progress 50 %\r"
        "rcopt design: interrupted (SIGINT)"
        "partial"
    )


# --------------------------------------------------------------------------------------------
# Flags refused at once, naming the flag (the new-user trial of session 4)
# --------------------------------------------------------------------------------------------

SWEEP_WORK = (*HEAVY, "rcopt.sweep.run_sweep")


@pytest.mark.parametrize("argv, message", [
    (["simulate", "--task", "painting", "--iterations", "0"],
     "rcopt simulate: error: --iterations = 0; expected a whole number >= 1."),
    (["design", "--task", "painting", "--iterations", "-3"],
     "rcopt design: error: --iterations = -3; expected a whole number >= 1."),
    (["codegen", "--task", "painting", "--out", "OUT", "--iterations", "0"],
     "rcopt codegen: error: --iterations = 0; expected a whole number >= 1."),
    (["sweep", "--task", "painting_sweep", "--samples", "2", "--workers", "0", "--out", "OUT"],
     "rcopt sweep: error: --workers = 0; expected a whole number >= 1."),
    (["sweep", "--task", "painting_sweep", "--samples", "2", "--iterations", "0", "--out", "OUT"],
     "rcopt sweep: error: --iterations = 0; expected a whole number >= 1."),
    # as the other counts (they said "expected a positive number", "a number >= 0")
    (["sweep", "--task", "painting_sweep", "--samples", "0", "--out", "OUT"],
     "rcopt sweep: error: --samples = 0; expected a whole number >= 1."),
    (["sweep", "--task", "painting_sweep", "--samples", "2", "--search-starts", "-1", "--out",
      "OUT"], "rcopt sweep: error: --search-starts = -1; expected a whole number >= 0."),
    # not whole numbers: one line naming the flag (argparse printed its usage, then
    # "argument --iterations: invalid int value: '2.5'")
    (["simulate", "--task", "painting", "--iterations", "2.5"],
     "rcopt simulate: error: --iterations = '2.5'; expected a whole number >= 1."),
    (["design", "--task", "painting", "--iterations", "ten", "--out", "OUT"],
     "rcopt design: error: --iterations = 'ten'; expected a whole number >= 1."),
    (["codegen", "--task", "painting", "--out", "OUT", "--iterations", "1e3"],
     "rcopt codegen: error: --iterations = '1e3'; expected a whole number >= 1."),
    (["sweep", "--task", "painting_sweep", "--samples", "x", "--out", "OUT"],
     "rcopt sweep: error: --samples = 'x'; expected a whole number >= 1."),
    (["sweep", "--task", "painting_sweep", "--samples", "2", "--workers", "2.0", "--out", "OUT"],
     "rcopt sweep: error: --workers = '2.0'; expected a whole number >= 1."),
    (["sweep", "--task", "painting_sweep", "--samples", "2", "--iterations", "", "--out", "OUT"],
     "rcopt sweep: error: --iterations = ''; expected a whole number >= 1."),
    (["sweep", "--task", "painting_sweep", "--samples", "2", "--search-starts", "one", "--out",
      "OUT"], "rcopt sweep: error: --search-starts = 'one'; expected a whole number >= 0."),
    (["sweep", "--task", "painting_sweep", "--samples", "2", "--search-rounds", "0.5", "--out",
      "OUT"], "rcopt sweep: error: --search-rounds = '0.5'; expected a whole number >= 0."),
    # argparse's other refusals, one line too
    (["design", "--task", "painting", "--placement", "even", "--out", "OUT"],
     "rcopt design: error: --placement = 'even'; expected one of 'uniform', 'nonuniform', "
     "'optimized'."),
    (["verify", "--task", "painting", "--samples", "3"],
     "rcopt verify: error: unrecognized arguments: --samples 3; see `rcopt verify --help`."),
    (["sweep", "--task", "painting_sweep", "--out", "OUT"],
     "rcopt sweep: error: the following arguments are required: --samples; see `rcopt sweep "
     "--help`."),
    (["desing", "--task", "painting"],
     "rcopt: error: 'desing' is not a command; expected one of 'tasks', 'check', 'simulate', "
     "'verify', 'design', 'codegen', 'sweep'."),
    (["design", "--task", "painting", "--methods", "cubic,quintc", "--out", "OUT"],
     "rcopt design: error: --methods = 'cubic,quintc': 'quintc' is not a spline method; expected "
     "a comma-separated list of distinct spline methods from cubic, improved, quintic, "
     "rational."),
    (["design", "--task", "painting", "--methods", ",", "--out", "OUT"],
     "rcopt design: error: --methods = ','; expected a comma-separated list of distinct spline "
     "methods from cubic, improved, quintic, rational."),
    (["design", "--task", "painting", "--methods", "cubic,cubic", "--out", "OUT"],
     "rcopt design: error: --methods = 'cubic,cubic' repeats a method; expected a "
     "comma-separated list of distinct spline methods from cubic, improved, quintic, rational."),
    (["verify", "--task", "painting", "--out", ""],
     "rcopt verify: error: --out '': an empty path; expected a folder path."),
    (["check", "--task", " "],
     "rcopt check: error: --task ' ': an empty name; expected a shipped task's name (see "
     "`rcopt tasks`) or the path to a TOML problem file."),
    # the sweep ran into its default folder (sweep-<task>) with --out ''
    (["sweep", "--task", "painting_sweep", "--samples", "2", "--out", ""],
     "rcopt sweep: error: --out '': an empty path; expected a folder path."),
    # --workers was ignored with --scheduler
    (["sweep", "--task", "painting_sweep", "--samples", "2", "--workers", "3", "--scheduler",
      "tcp://127.0.0.1:8786", "--out", "OUT"],
     "rcopt sweep: error: --workers 3 with --scheduler tcp://127.0.0.1:8786: the scheduler's "
     "own workers run the study; expected --workers only for the local cluster (without "
     "--scheduler)."),
])
def test_bad_flags_are_refused_before_any_work_naming_the_flag(argv, message, tmp_path,
                                                               monkeypatch, capsys):
    _forbid(monkeypatch, *SWEEP_WORK)
    argv = [str(tmp_path / "o") if a == "OUT" else a for a in argv]
    code = cli.main(argv)
    err = capsys.readouterr().err
    assert code == 2 and err == message + "\n", err
    assert not (tmp_path / "o").exists()


def test_design_scope_set_without_uncertainty_is_refused_before_any_work(tmp_path, monkeypatch,
                                                                         capsys):
    # it used to run the references, simulations and codegen (about 20 s) and fail at stability
    _forbid(monkeypatch, *HEAVY, "rcopt.trajectory.design_reference")
    code = cli.main(["design", "--task", "painting", "--scope", "set", "--out",
                     str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert "painting.toml: no [uncertainty] section; --scope set" in err
    assert not (tmp_path / "o").exists()


def test_verify_robustness_of_a_urdf_arm_is_refused_not_ignored(tmp_path, monkeypatch, capsys):
    # it used to run the URDF certificate (about a minute) without the margins asked for
    _forbid(monkeypatch, *HEAVY, "rcopt.certificate.certify_urdf")
    code = cli.main(["verify", "--task", "ur5_painting", "--robustness"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith("rcopt verify: error: --robustness with ")
    assert "[robot].urdf = 'robots/ur5.urdf'" in err and "planar arm" in err


@pytest.mark.parametrize("kind", ["under a file", "unwritable"])
def test_a_bad_sweep_out_is_refused_before_the_cluster_starts(kind, tmp_path, monkeypatch,
                                                              capsys):
    # it used to end in an OSError traceback (exit 1) once the study folder was made
    _forbid(monkeypatch, *SWEEP_WORK)
    out, _ = _bad_out(kind, tmp_path, monkeypatch)
    code = cli.main(["sweep", "--task", "painting_sweep", "--samples", "2", "--out", out])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith("rcopt sweep: error: --out ")


def test_sweep_still_resumes_into_an_existing_folder(tmp_path, monkeypatch, capsys):
    seen = []

    def fake_run(spec, out, settings, *, force=False):
        seen.append(out)
        raise KeyboardInterrupt  # stop here: the folder was accepted

    monkeypatch.setattr("rcopt.sweep.run_sweep", fake_run)
    (tmp_path / "study").mkdir()
    (tmp_path / "study" / "study.json").write_text("{}")
    for out in (tmp_path / "study", tmp_path / "new"):
        assert cli.main(["sweep", "--task", "painting_sweep", "--samples", "2", "--out",
                         str(out)]) == 130
    assert seen == [str(tmp_path / "study"), str(tmp_path / "new")]
    assert not (tmp_path / "new").exists()


def test_readme_command_table_shows_every_flag():
    """README.md's table of commands lists each subcommand's flags (a user reads it first)."""
    import argparse
    import re

    readme = (ROOT / "README.md").read_text()
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    missing = {}
    for name, p in sub.choices.items():
        rows = [line for line in readme.splitlines() if line.startswith(f"| `rcopt {name}")]
        assert len(rows) == 1, name
        flags = {s for a in p._actions for s in a.option_strings if s.startswith("--")}
        flags -= {"--help", "--debug"}  # --debug: described once, below the table
        shown = set(re.findall(r"--[a-z][a-z-]*", rows[0]))
        if flags - shown:
            missing[name] = sorted(flags - shown)
    assert not missing, missing


def test_out_message_names_the_flag_once():
    """A library message that already names --out (rcopt.sweep's study folder) is not prefixed
    again ('--out --out runs/x: holds another study', new-user trial); one that does not is."""
    from rcopt.errors import OutputExistsError

    study = OutputExistsError("--out runs/x: holds another study (differs in trials); ...")
    assert cli._out_message(study).startswith("--out runs/x: holds another study")
    plain = OutputExistsError("runs/y: exists and is not empty.", reason="not_empty")
    assert cli._out_message(plain) == ("--out runs/y: exists and is not empty. Use --force to "
                                       "replace a folder rcopt wrote.")


def test_verify_says_it_is_still_certifying_during_long_work(monkeypatch, capsys):
    """A set-scope verify says before its work that it takes minutes, and every
    VERIFY_HEARTBEAT_S seconds that it is still working (it printed nothing for 5 minutes;
    new-user trial). The certificate is replaced by a slow stand-in here."""
    import time

    import rcopt.certificate
    from rcopt.errors import InputError

    def slow(spec, **kwargs):
        time.sleep(1.2)
        raise InputError("stand-in certificate: stop here")

    monkeypatch.setattr(rcopt.certificate, "certify_problem", slow)
    monkeypatch.setattr(cli, "VERIFY_HEARTBEAT_S", 0.0)
    assert cli.main(["verify", "--task", "painting_sweep", "--scope", "set"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("rcopt verify: certifying every plant of [uncertainty] of ")
    beats = [line for line in err if line.startswith("rcopt verify: ... still certifying after")]
    assert beats and all(line.endswith("s (every plant of [uncertainty])") for line in beats)
    assert err[-1] == "rcopt verify: error: stand-in certificate: stop here"


def test_a_long_design_stage_says_it_is_still_running(tmp_path, monkeypatch, capsys):
    """Every DESIGN_HEARTBEAT_S seconds of a stage, '[stage method] ... still running after N
    s' on stderr (a URDF arm's 35 s stages were silent; new-user trial); none after the stage
    is done, none with --quiet."""
    import time

    import rcopt.pipeline
    import rcopt.report

    def fake_design(spec, *, progress, **kwargs):
        ev = rcopt.pipeline.StageEvent
        progress(ev(stage="simulation", method="quintic", state="start"))
        time.sleep(1.2)
        progress(ev(stage="simulation", method="quintic", state="done", elapsed_s=1.2))
        time.sleep(0.8)
        return _FakeDesign(True, True)

    monkeypatch.setattr(rcopt.pipeline, "design", fake_design)
    monkeypatch.setattr(rcopt.report, "write_report",
                        lambda result, out, force, worker, figures: Path(out))
    monkeypatch.setattr(cli, "DESIGN_HEARTBEAT_S", 0.0)
    assert cli.main(["design", "--task", "painting", "--out", str(tmp_path / "r")]) == 0
    err = capsys.readouterr().err.splitlines()
    done = err.index("[simulation quintic] done in 1.20 s")
    beats = [i for i, line in enumerate(err)
             if line.startswith("[simulation quintic] ... still running after ")]
    assert beats and max(beats) < done
    assert cli.main(["design", "--task", "painting", "--out", str(tmp_path / "q"),
                     "--quiet"]) == 0
    assert capsys.readouterr().err == ""


def test_verify_box_task_certifies_a_urdf_arm_over_the_task_joint_box(monkeypatch, capsys):
    """--box task: the URDF arm's certificate over rcopt.box_certificate.task_joint_box (as
    rcopt design), not the URDF's whole box (which refuses ur5_painting; new-user trial);
    refused at once for a planar arm."""
    import rcopt.certificate
    from rcopt.box_certificate import task_joint_box
    from rcopt.errors import InputError
    from rcopt.problem import load_problem, resolve_task

    seen = []

    def fake(spec, *, scope, box=None, setup=None):
        seen.append(box)
        raise InputError("stand-in certificate: stop here")

    monkeypatch.setattr(rcopt.certificate, "certify_urdf", fake)
    assert cli.main(["verify", "--task", "ur5_painting", "--box", "task"]) == 2
    assert cli.main(["verify", "--task", "ur5_painting"]) == 2
    want = task_joint_box(load_problem(resolve_task("ur5_painting")))
    assert seen[1] is None and seen[0] is not None
    assert (seen[0].lower, seen[0].upper, seen[0].label) == (want.lower, want.upper, want.label)
    capsys.readouterr()
    assert cli.main(["verify", "--task", "painting", "--box", "task"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rcopt verify: error: --box task with ") and "planar arm" in err


def test_the_law_comparison_has_its_own_stage_line(tmp_path):
    """rcopt design --laws: the comparison's lines are '[laws <method>] ...', not a second
    '[simulation <method>] ...' that reads as the method's simulation run again."""
    from rcopt.pipeline import design
    from rcopt.problem import load_problem

    lines: list[str] = []
    design(load_problem(painting_variant(tmp_path, SMALL)), methods=["cubic"], iterations=2,
           codegen=False, laws=("pd",), progress=lambda event: lines.append(event.line()))
    assert lines.count("[simulation cubic] ...") == 1, lines
    start = lines.index("[laws cubic] ...")
    done = [x for x in lines[start:] if x.startswith("[laws cubic] done in ")]
    assert len(done) == 1 and done[0].split(": ", 1)[1].startswith("pd "), lines
    assert done[0].endswith(" rad"), done


def test_quiet_silences_the_progress_lines_of_verify_and_sweep(tmp_path, monkeypatch, capsys):
    """--quiet, as rcopt design's: verify's start line and 'still certifying' lines, and the
    sweep's progress (rcopt.sweep.SweepSettings.progress), are off; errors still show."""
    import time

    import rcopt.certificate
    import rcopt.sweep
    from rcopt.errors import InputError

    def slow(spec, **kwargs):
        time.sleep(0.8)
        raise InputError("stand-in certificate: stop here")

    monkeypatch.setattr(rcopt.certificate, "certify_problem", slow)
    monkeypatch.setattr(cli, "VERIFY_HEARTBEAT_S", 0.0)
    assert cli.main(["verify", "--task", "painting_sweep", "--scope", "set", "--quiet"]) == 2
    assert capsys.readouterr().err == "rcopt verify: error: stand-in certificate: stop here\n"
    seen = []

    def fake_run(spec, out, settings, *, force=False):
        seen.append(settings.progress)
        raise InputError("stand-in study: stop here")

    monkeypatch.setattr(rcopt.sweep, "run_sweep", fake_run)
    for quiet in ([], ["--quiet"]):
        assert cli.main(["sweep", "--task", "painting_sweep", "--samples", "2", "--out",
                         str(tmp_path / "s"), *quiet]) == 2
    assert seen == [True, False]


def test_readme_and_tutorial_describe_the_progress_lines():
    """The 'still running' lines as the code prints them, at its intervals, are in README.md
    and docs/tutorial.md (where a user meets them), with --quiet that drops them."""
    import re

    from rcopt import trajectory

    ipopt = trajectory._Heartbeat("quintic", "optimized placement", None)
    lines = {
        "design": f"[simulation quintic] ... still running after {cli.DESIGN_HEARTBEAT_S:.0f} s",
        "ipopt": f"{ipopt.prefix} after {trajectory.HEARTBEAT_S:.0f} s{ipopt.suffix}",
        "verify": (f"rcopt verify: ... still certifying after {cli.VERIFY_HEARTBEAT_S:.0f} s "
                   f"({cli._VERIFY_SCOPES['plant']})"),
    }
    for doc in ("README.md", "docs/tutorial.md"):
        text = " ".join((ROOT / doc).read_text().split())  # as wrapped
        for name, line in lines.items():
            assert line in text, (doc, name, line)
        assert re.search(r"`--quiet` drops (them|these lines)", text), doc


def test_long_simulate_and_codegen_say_they_are_still_running(tmp_path, monkeypatch, capsys):
    """rcopt codegen (a URDF arm's package takes tens of seconds) and rcopt simulate off a
    terminal (its bar shows on one only) print a 'still running' line every
    DESIGN_HEARTBEAT_S seconds; --quiet / --no-progress drop it (both were silent)."""
    import time

    import rcopt.codegen
    import rcopt.simulation
    from rcopt.errors import InputError

    def slow(*args, **kwargs):
        time.sleep(1.2)
        raise InputError("stand-in: stop here")

    monkeypatch.setattr(rcopt.simulation, "simulate", slow)
    monkeypatch.setattr(rcopt.codegen, "write_package", slow)
    monkeypatch.setattr(rcopt.codegen, "require_compiler", lambda: None)
    monkeypatch.setattr(cli, "DESIGN_HEARTBEAT_S", 0.0)
    runs = {
        "simulate": (["simulate", "--task", "painting"], "--no-progress",
                     " (trials of painting.toml)"),
        "codegen": (["codegen", "--task", "painting", "--out", str(tmp_path / "c")], "--quiet",
                    " (the learning trials, the C package and its compilation)"),
    }
    for name, (argv, quiet, suffix) in runs.items():
        assert cli.main(argv) == 2
        err = capsys.readouterr().err.splitlines()
        beats = [x for x in err if x.startswith(f"rcopt {name}: ... still running after ")]
        assert beats and all(x.endswith(" s" + suffix) for x in beats), err
        assert err[-1] == f"rcopt {name}: error: stand-in: stop here"
        assert cli.main([*argv, quiet]) == 2
        assert capsys.readouterr().err == f"rcopt {name}: error: stand-in: stop here\n"
