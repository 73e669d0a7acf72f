"""Tests of rcopt.codegen: the generated C99 controller package.

Oracles: agreement of independent evaluations of the same loop (the generated C compiled by gcc
against CasADi's virtual machine and rcopt.ilc's numpy learning law; the generated copy of
rcopt.simulation's RK4 step against rcopt.simulation's compiled rollout), invariants of the
package (it compiles with -Werror under gcc, make and cmake; no heap, no mutable global or
static state, seen in the object files' symbol tables), and the acceptance lines of issue 7
(same RMS as rcopt simulate to 1e-9, a step within 1 us, atomic --out, compiler message).
"""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import rcopt.codegen as cg
import rcopt.codegen._package as cg_package
from rcopt._native import find_compiler
from rcopt.cli import main
from rcopt.codegen._cgen import _silence_unused
from rcopt.errors import BuildError, CompilerNotFoundError, InputError, OutputExistsError
from rcopt.problem import load_problem
from rcopt.sampled_loop import SampledDataLoop, controller_functions
from rcopt.simulation import simulate

ROOT = Path(__file__).resolve().parents[1]
PAINTING = ROOT / "rcopt" / "problems" / "painting.toml"
ITERATIONS = 3

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler (gcc, cc, $CC)")


@pytest.fixture(scope="module")
def spec():
    return load_problem(PAINTING)


@pytest.fixture(scope="module")
def reference(spec):
    from rcopt.trajectory import reference_for

    return reference_for(spec)


@pytest.fixture(scope="module")
def package(spec, reference, tmp_path_factory):
    """The painting package with the u_l of trial 3, written once for the module."""
    out = tmp_path_factory.mktemp("codegen") / "painting"
    return cg.write_package(spec, out, iterations=ITERATIONS, reference=reference)


@pytest.fixture(scope="module")
def example(package, tmp_path_factory):
    """The example compiled with gcc -std=c99 -Wall -Wextra -Werror -O2."""
    if find_compiler() is None:
        pytest.skip("no C compiler (gcc, cc, $CC)")
    return cg.build_example(package.out_dir, tmp_path_factory.mktemp("build"))


def _variant(spec):
    """Other branches: torque-form law with a Q-filter and Delta = 5 samples, observer B,
    active saturation."""
    return dataclasses.replace(
        spec,
        ilc=dataclasses.replace(spec.ilc, form="torque", kp=(400.0, 150.0), kd=(40.0, 15.0),
                                Delta_s=0.005, q_filter_cutoff_hz=20.0),
        observer=dataclasses.replace(spec.observer, form="B", gain=(50.0, 20.0)),
        controller=dataclasses.replace(spec.controller, torque_limit=(250.0, 60.0)),
    )


# --------------------------------------------------------------------------------------------
# The package
# --------------------------------------------------------------------------------------------


def test_package_has_the_promised_files(package):
    names = set(package.files)
    for required in ("README.md", "main.c", "Makefile", "CMakeLists.txt", "rcopt_controller.h",
                     "rcopt_controller.c", "rcopt_controller_casadi.c", "rcopt_plant.c"):
        assert required in names
        assert (package.out_dir / required).is_file()
    header = (package.out_dir / "rcopt_controller.h").read_text()
    for api in ("rcopt_controller_step", "rcopt_ilc_update", "rcopt_set_feedforward",
                "RCOPT_STEP_WORK_SIZE", "RCOPT_ILC_WORK_SIZE", "RCOPT_N_SAMPLES 6001"):
        assert api in header
    # the casadi Functions are named, and their names are the C symbols
    code = (package.out_dir / "rcopt_controller_casadi.c").read_text()
    assert "int rcopt_ctl_step(const casadi_real** arg" in code
    assert "rcopt_ilc_scale" in code  # painting uses the scaled law


def test_tables_are_the_reference_and_learning_input(package):
    text = (package.out_dir / "rcopt_controller_data.c").read_text()

    def table(name):
        body = re.search(rf"{name}\[\d+\] = \{{(.*?)\}};", text, re.S).group(1)
        return np.array([float(x) for x in body.replace("\n", " ").split(",")])

    loop = package.loop
    np.testing.assert_array_equal(table("rcopt_q_r_table"), loop.q_r.ravel())
    np.testing.assert_array_equal(table("rcopt_ddq_r_table"), loop.ddq_r.ravel())
    np.testing.assert_array_equal(table("rcopt_ilc_state_table"), package.v.ravel())
    u_l = loop.law.learning_input(package.v)
    np.testing.assert_allclose(table("rcopt_u_l_table"), u_l.ravel(), rtol=1e-13, atol=1e-12)


@needs_cc
def test_no_heap_and_no_mutable_global_or_static_state(package, tmp_path):
    """The controller's object files have no .data/.bss symbols and call no allocator."""
    cc = find_compiler()
    for src in ("rcopt_controller.c", "rcopt_controller_casadi.c", "rcopt_controller_data.c"):
        obj = tmp_path / (src + ".o")
        subprocess.run([cc, *cg.CODEGEN_CFLAGS, "-c", "-o", str(obj), str(package.out_dir / src)],
                       check=True)
        nm = shutil.which("nm")
        if nm is None:
            pytest.skip("nm not found")
        symbols = subprocess.run([nm, str(obj)], capture_output=True, text=True,
                                 check=True).stdout.split("\n")
        mutable = [s for s in symbols if re.match(r"^\S*\s+[bBdDcC]\s", s)]
        assert not mutable, f"{src}: mutable data {mutable}"
        undefined = {s.split()[-1] for s in symbols if re.match(r"^\s+U\s", s)}
        assert not undefined & {"malloc", "calloc", "realloc", "free"}, src


def test_templates_are_package_files_and_no_c_lives_in_python():
    """The hand-written C, the example, the build files and the README are real files shipped
    in the package (read with importlib.resources), and the Python modules hold no C."""
    from importlib import resources

    folder = resources.files("rcopt.codegen").joinpath("templates")
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        f"{name}.in" for name in cg_package.TEMPLATES)
    for name in cg_package.TEMPLATES:
        assert cg_package._template(name).template == folder.joinpath(f"{name}.in").read_text()
    for py in (ROOT / "rcopt" / "codegen").glob("*.py"):
        text = py.read_text()
        for marker in ("#ifndef RCOPT_", "int main(", "cmake_minimum_required", ".PHONY",
                       "int rcopt_ilc_update("):
            assert marker not in text, (py.name, marker)


def test_build_package_reuses_a_simulation(spec, reference, tmp_path, monkeypatch):
    """Given the finished ILC run, build_package simulates nothing, compiles in that run's
    last u_l, and gives the same bytes as write_package running the ILC itself."""
    written = cg.write_package(spec, tmp_path / "pkg", iterations=2, reference=reference,
                               learning="simulation")
    sim = simulate(spec, reference=reference, iterations=2, progress=False)

    def no_simulation(*args, **kwargs):
        raise AssertionError("simulated again")

    monkeypatch.setattr(cg_package, "simulate", no_simulation)
    pkg = cg.build_package(spec, reference=reference, simulation=sim, learning="simulation")
    assert pkg.result.out_dir is None and pkg.result.trial == 2
    assert pkg.result.rms_continuous_rad == sim.rms_rad[-1]
    on_disk = sorted(p.name for p in written.out_dir.iterdir() if p.name != ".rcopt-output")
    assert sorted(pkg.files) == on_disk  # on disk, plus the marker that rcopt wrote the folder
    for name, content in pkg.files.items():
        assert content == (written.out_dir / name).read_bytes(), name
    np.testing.assert_array_equal(pkg.result.u_l_simulation, sim.last.u_l)
    with pytest.raises(InputError, match="iterations = 3, but the simulation passed ran 2"):
        cg.build_package(spec, reference=reference, simulation=sim, iterations=3)
    with pytest.raises(InputError, match=r"u_l of shape \(6001, 2\); expected \(3001, 2\)"):
        cg.build_package(spec, reference=reference, simulation=sim, duration_s=3.0)
    if find_compiler() is not None:  # the package in memory builds and checks as written
        rel = cg.check_example(pkg)
        assert max(rel) <= cg.CHECK_RTOL, rel
    # a trial of another duration (a reference designed with a free duration): its own horizon
    short = simulate(spec, reference=reference, iterations=1, progress=False, duration_s=3.0)
    pkg3 = cg.build_package(spec, reference=reference, simulation=short, learning="simulation",
                            duration_s=3.0)
    assert b"#define RCOPT_N_SAMPLES 3001\n" in pkg3.files["rcopt_controller.h"]
    assert pkg3.result.n_samples == 3001 and pkg3.result.rms_continuous_rad == short.rms_rad[-1]


@needs_cc
def test_build_failures_are_build_errors(package, tmp_path):
    """A compiler that fails on the package and an example that exits non-zero raise
    BuildError (an RcoptError and a RuntimeError), not a missing-compiler or input error."""
    broken = tmp_path / "pkg"
    shutil.copytree(package.out_dir, broken)
    (broken / "main.c").write_text("int main(void) { return undefined_name; }\n")
    with pytest.raises(BuildError, match=r"(?s)failed on .*expected the generated package to "
                                         r"compile cleanly") as err:
        cg.build_example(broken, tmp_path / "build")
    assert isinstance(err.value, RuntimeError) and not isinstance(err.value,
                                                                 CompilerNotFoundError)
    failing = tmp_path / "failing"
    failing.write_text("#!/bin/sh\necho 'trial 1 failed: error 3' >&2\nexit 1\n")
    failing.chmod(0o755)
    with pytest.raises(BuildError, match=r"exited with 1: trial 1 failed"):
        cg.run_example(failing, 1)
    silent = tmp_path / "silent"
    silent.write_text("#!/bin/sh\nexit 0\n")
    silent.chmod(0o755)
    with pytest.raises(BuildError, match="printed no RMS error"):
        cg.run_example(silent, 1)


def test_silence_unused_casts_every_parameter():
    code = "static int f(const double** arg, double* w, int mem) {\n  return 0;\n}\n"
    fixed = _silence_unused(code)
    assert "(void)arg; (void)w; (void)mem;" in fixed
    assert _silence_unused("int g(void) {\n}\n") == "int g(void) {\n}\n"


# --------------------------------------------------------------------------------------------
# C against Python
# --------------------------------------------------------------------------------------------


def test_c_trials_match_the_python_loop(package, example):
    """Three trials on the target (controller step, plant, rcopt_ilc_update with Delta and the
    scaled law) against SampledDataLoop with rcopt.ilc's update: to 1e-9 relative."""
    rms_c = cg.run_example(example, 3)
    trials = package.loop.run_trials(package.v, 3)
    rms_py = [t.rms_rad for t in trials]
    assert len(rms_c) == 3
    np.testing.assert_allclose(rms_c, rms_py, rtol=1e-9)
    assert rms_c[0] == pytest.approx(package.rms_sampled_rad, rel=1e-9)
    assert rms_c[2] < 0.5 * rms_c[0]  # the learning on the target works


def test_continuous_check_prints_the_rms_of_rcopt_simulate(spec, package, example):
    """Acceptance: the example prints the RMS error of `rcopt simulate` for the same trial."""
    rms_cont = cg.run_example(example, continuous=True)[0]
    sim = simulate(spec, iterations=ITERATIONS, progress=False)  # independently, own reference
    assert rms_cont == pytest.approx(sim.rms_rad[-1], rel=1e-9)
    assert rms_cont == pytest.approx(package.rms_continuous_rad, rel=1e-9)


def test_cli_simulate_prints_the_same_rms(package, example, capsys):
    # 3 trials do not reach [ilc].converged_ratio (last / first 0.227): exit 1, the RMS lines
    # printed all the same
    assert main(["simulate", "--task", str(PAINTING), "--iterations", str(ITERATIONS),
                 "--no-progress"]) == 1
    printed = re.search(rf"RMS error trial {ITERATIONS}: (\S+) rad", capsys.readouterr().out)
    rms_cont = cg.run_example(example, continuous=True)[0]
    assert float(printed.group(1)) == pytest.approx(rms_cont, rel=5e-4)  # printed to 4 digits


def test_sampled_data_is_close_to_continuous_and_euler_beats_rk4(spec, package):
    """How far the deployed (sampled) loop is from the simulator's continuous-time one, trial 1
    (u_l = 0): within 3 %; the Euler observer step is closer than RK4 with p held."""
    sim = simulate(spec, reference=package.loop.reference_half, iterations=1, progress=False)
    zero = np.zeros_like(package.loop.q_r)
    euler = package.loop.run_trial(zero).rms_rad
    rk4 = SampledDataLoop(spec, reference=package.loop.reference_half,
                          observer_step="rk4").run_trial(zero).rms_rad
    cont = sim.rms_rad[0]
    assert abs(euler - cont) / cont < 0.03
    assert abs(euler - cont) < 0.5 * abs(rk4 - cont)
    # after learning, trial 3: sampled-data ILC within 1 % of the simulator's
    assert abs(package.rms_sampled_rad - package.rms_continuous_rad) < 0.01 * (
        package.rms_continuous_rad)


@needs_cc
def test_variant_torque_law_q_filter_observer_b_saturation(spec, reference, tmp_path):
    var = _variant(spec)
    res = cg.write_package(var, tmp_path / "pkg", iterations=2, reference=reference)
    header = (res.out_dir / "rcopt_controller.h").read_text()
    assert "#define RCOPT_ILC_Q_FILTER 1" in header and "#define RCOPT_ILC_DELTA 5" in header
    exe = cg.build_example(res.out_dir, tmp_path / "build")
    rms_c = cg.run_example(exe, 3)
    rms_py = [t.rms_rad for t in res.loop.run_trials(res.v, 3)]
    np.testing.assert_allclose(rms_c, rms_py, rtol=1e-9)
    assert rms_c[0] == pytest.approx(res.rms_sampled_rad, rel=1e-9)
    tau = res.loop.run_trial(res.loop.law.learning_input(res.v)).tau
    assert np.max(np.abs(tau[:, 0])) == pytest.approx(250.0)  # saturation is active
    rms_cont = cg.run_example(exe, continuous=True)[0]
    assert rms_cont == pytest.approx(res.rms_continuous_rad, rel=1e-9)


@needs_cc
def test_variant_without_observer_torque_law_without_filter(spec, reference, tmp_path):
    var = dataclasses.replace(
        spec,
        ilc=dataclasses.replace(spec.ilc, form="torque", kp=(300.0, 100.0), kd=(30.0, 10.0)),
        observer=dataclasses.replace(spec.observer, enabled=False),
    )
    res = cg.write_package(var, tmp_path / "pkg", iterations=2, reference=reference)
    assert "#define RCOPT_N_OBSERVER_STATES 0" in (res.out_dir / "rcopt_controller.h").read_text()
    assert "rcopt_ilc_scale" not in (res.out_dir / "rcopt_controller_casadi.c").read_text()
    exe = cg.build_example(res.out_dir, tmp_path / "build")
    np.testing.assert_allclose(cg.run_example(exe, 2),
                               [t.rms_rad for t in res.loop.run_trials(res.v, 2)], rtol=1e-9)
    assert cg.run_example(exe, continuous=True)[0] == pytest.approx(res.rms_continuous_rad,
                                                                    rel=1e-9)


def test_default_run_prints_both_trials(package, example):
    out = subprocess.run([str(example)], capture_output=True, text=True, check=True).stdout
    rms = [float(x) for x in re.findall(r"RMS error (\S+) rad", out)]
    assert rms == pytest.approx([package.rms_sampled_rad, package.rms_continuous_rad], rel=1e-9)


def test_observer_gain_beyond_the_step_limit_is_refused(spec):
    fast = dataclasses.replace(spec, observer=dataclasses.replace(spec.observer,
                                                                  gain=(1500.0, 40.0)))
    with pytest.raises(InputError, match=r"K h|eigenvalue times h of 1\.5"):
        controller_functions(fast)
    assert controller_functions(fast, observer_step="rk4")["step"].name() == "rcopt_ctl_step"


# --------------------------------------------------------------------------------------------
# Builds and benchmark
# --------------------------------------------------------------------------------------------


def _no_warnings(proc):
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0, text[-2000:]
    assert "warning" not in text.lower(), text[-2000:]


@pytest.mark.skipif(shutil.which("make") is None, reason="make not found")
@needs_cc
def test_make_builds_without_warnings(package, tmp_path):
    work = tmp_path / "pkg"
    shutil.copytree(package.out_dir, work)
    _no_warnings(subprocess.run(["make"], cwd=work, capture_output=True, text=True))
    rms = cg.run_example(work / "rcopt_example", 1)[0]
    assert rms == pytest.approx(package.rms_sampled_rad, rel=1e-9)


@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake not found")
@needs_cc
def test_cmake_builds_without_warnings(package, tmp_path):
    build = tmp_path / "build"
    _no_warnings(subprocess.run(["cmake", "-S", str(package.out_dir), "-B", str(build)],
                                capture_output=True, text=True))
    _no_warnings(subprocess.run(["cmake", "--build", str(build)], capture_output=True, text=True))
    rms = cg.run_example(build / "rcopt_example", 1)[0]
    assert rms == pytest.approx(package.rms_sampled_rad, rel=1e-9)


@pytest.mark.slow  # a wall-clock bound: not for a loaded runner (benchmarks/controller_step.py)
def test_controller_step_within_one_microsecond(example):
    out = subprocess.run([str(example), "--bench", "50"], capture_output=True, text=True,
                         check=True).stdout
    ns = float(re.search(r"controller step: (\S+) ns per step", out).group(1))
    assert 0 < ns <= 1000.0, out


# --------------------------------------------------------------------------------------------
# Output folder and command line
# --------------------------------------------------------------------------------------------


def test_write_package_never_clobbers_and_is_atomic(spec, reference, tmp_path, monkeypatch):
    out = tmp_path / "pkg"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(OutputExistsError, match="not empty"):
        cg.write_package(spec, out, iterations=1)
    assert (out / "keep.txt").read_text() == "mine"
    (out / ".rcopt-output").write_text("")  # force replaces only a folder rcopt wrote

    def broken(*args, **kwargs):
        raise InputError("boom")

    monkeypatch.setattr(cg_package, "_package_files", broken)
    with pytest.raises(InputError, match="boom"):
        cg.write_package(spec, out, iterations=1, force=True, reference=reference)
    assert (out / "keep.txt").read_text() == "mine"  # untouched by the failed run
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pkg"]  # no temporary left


@needs_cc
def test_cli_codegen(tmp_path, capsys):
    out = tmp_path / "pkg"
    argv = ["codegen", "--task", str(PAINTING), "--out", str(out), "--iterations", "1"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "C example" in printed and (out / "main.c").is_file()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--force" in err
    (out / "stale.txt").write_text("old")
    assert main([*argv, "--force"]) == 0
    assert not (out / "stale.txt").exists() and (out / "main.c").is_file()


def test_cli_without_compiler_says_so_in_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))  # no gcc, no cc
    with pytest.raises(CompilerNotFoundError):
        cg.require_compiler()
    out = tmp_path / "pkg"
    assert main(["codegen", "--task", str(PAINTING), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no C compiler" in err[0]
    assert not out.exists()


# --------------------------------------------------------------------------------------------
# A model-based law: its u_l in the package, its name in the README and the CLI line, and the
# table path a host-side update takes between trials
# --------------------------------------------------------------------------------------------

NO_ITERATIONS = 2


def _c_table(text, name):
    body = re.search(rf"{name}\[\d+\] = \{{(.*?)\}};", text, re.S).group(1)
    return np.array([float(x) for x in body.replace("\n", " ").split(",")])


@pytest.fixture(scope="module")
def spec_no(spec):
    """painting with [ilc].law = "norm-optimal"."""
    return dataclasses.replace(spec, ilc=dataclasses.replace(spec.ilc, law="norm-optimal"))


@pytest.fixture(scope="module")
def no_sim(spec_no, reference):
    """The norm-optimal law's own ILC run, independently of the package."""
    return simulate(spec_no, reference=reference, iterations=NO_ITERATIONS, progress=False)


@pytest.fixture(scope="module")
def no_package(spec_no, reference, tmp_path_factory):
    """The package of the norm-optimal file, as `rcopt codegen` builds it (it simulates the
    law itself)."""
    out = tmp_path_factory.mktemp("codegen_no") / "painting_no"
    return cg.write_package(spec_no, out, iterations=NO_ITERATIONS, reference=reference)


@pytest.fixture(scope="module")
def no_example(no_package, tmp_path_factory):
    """The norm-optimal package's example, compiled."""
    if find_compiler() is None:
        pytest.skip("no C compiler (gcc, cc, $CC)")
    return cg.build_example(no_package.out_dir, tmp_path_factory.mktemp("build_no"))


@pytest.fixture(scope="module")
def no_law(no_package):
    """The norm-optimal law of the package's trial setup, as the host runs it."""
    from rcopt.simulation import learning_law

    return learning_law(no_package.loop.setup)


def test_model_based_package_carries_that_laws_u_l(spec_no, no_sim, no_package, package):
    """The compiled-in u_l of a norm-optimal file is the norm-optimal law's u_l of its last
    trial (equal to round-off), not the PD law's learned in the sampled loop."""
    res = no_package
    assert res.law == "norm-optimal" and res.learning == "simulation"
    assert res.law_description == no_sim.learning and "norm-optimal law" in no_sim.learning
    data = (res.out_dir / "rcopt_controller_data.c").read_text()
    u_table = _c_table(data, "rcopt_u_l_table").reshape(no_sim.last.u_l.shape)
    np.testing.assert_allclose(u_table, no_sim.last.u_l, rtol=1e-15, atol=1e-13)
    np.testing.assert_array_equal(res.u_l, no_sim.last.u_l)
    assert res.rms_continuous_rad == no_sim.rms_rad[-1]
    # the sampled RMS is that of the same u_l in the package's sampled-data loop
    assert res.rms_sampled_rad == res.loop.run_trial(no_sim.last.u_l).rms_rad
    pd_u_l = res.loop.run_trials(res.loop.law.initial_state(res.n_samples), NO_ITERATIONS)[-1]
    assert np.max(np.abs(u_table - pd_u_l.u_l)) > 1e-3  # what it carried before: the PD law's
    # the learning state compiled in for rcopt_ilc_update continues from that u_l
    np.testing.assert_allclose(res.loop.law.learning_input(res.v), no_sim.last.u_l,
                               rtol=1e-12, atol=1e-12)
    with pytest.raises(InputError, match=r'\[ilc\]\.law = "norm-optimal" with learning='
                                         r'"sampled".*expected learning="simulation"'):
        cg.build_package(spec_no, simulation=no_sim, learning="sampled")
    assert package.law == "pd" and package.learning == "sampled"  # the PD default as before


def test_design_codegen_stage_names_the_law(spec_no, no_sim, no_package):
    """`rcopt design`'s codegen stage: the package of the best method's own trials (not
    simulated again) carries the law's u_l, and its one-line message names the law."""
    from types import SimpleNamespace

    from rcopt.pipeline import _run_codegen

    best = SimpleNamespace(method="quintic", simulation=no_sim)
    outcome = _run_codegen(spec_no, best, no_package.loop.setup)
    assert "(u_l of its norm-optimal law)" in outcome.message
    assert outcome.files["rcopt_controller_data.c"] == (
        no_package.out_dir / "rcopt_controller_data.c").read_bytes()
    assert outcome.status in ("checked", "not compiled"), outcome.message


def test_model_based_readme_and_summary_name_the_law(no_package, package):
    readme = (no_package.out_dir / "README.md").read_text()
    assert '**norm-optimal** learning law (`[ilc].law = "norm-optimal"`' in readme
    assert "continuous-time loop of `rcopt simulate`" in readme
    assert "`rcopt_ilc_update` in this package is not that law" in readme
    assert "./rcopt_example --u-l u_l.bin" in readme and "law_table(law, state" in readme
    lines = no_package.summary().splitlines()
    cont = next(x for x in lines if "continuous-time controller" in x)
    sampled = next(x for x in lines if "sampled-data controller" in x)
    assert cont.endswith("norm-optimal law)")
    assert f"u_l of trial {NO_ITERATIONS} of the norm-optimal law in rcopt simulate" in sampled
    assert any(x.startswith("between trials: the norm-optimal update runs on a host")
               for x in lines)
    pd_readme = (package.out_dir / "README.md").read_text()
    assert "**anticipatory PD** learning law" in pd_readme
    assert "`rcopt_ilc_update` runs this anticipatory PD law on the target" in pd_readme
    assert "pd law" in package.summary() and "between trials" not in package.summary()


def test_example_loads_a_law_table_and_tracks_with_it(spec_no, no_sim, no_package, no_example,
                                                      no_law, tmp_path):
    """The host path between trials: the norm-optimal update on the measurements of the
    simulation's last trial, written by law_table, read by the compiled example with
    rcopt_set_feedforward; the trial it runs is that of the Python sampled-data loop with
    that u_l, to 1e-9."""
    from rcopt.learning import TrialData
    from rcopt.learning.table import law_table, read_u_l_table

    law, exe = no_law, no_example
    last = no_sim.last
    state = law.update(last.u_l, TrialData(e=last.e, de=last.de, u_l=last.u_l,
                                           tau_hat=last.tau_hat))
    table = law_table(law, state, tmp_path / "u_l.bin")
    u_next = read_u_l_table(table, no_package.n_samples, spec_no.n_joints)
    np.testing.assert_array_equal(u_next, law.learning_input(state))
    rms_c = cg.run_example(exe, u_l_table=table)
    expected = no_package.loop.run_trial(u_next).rms_rad
    assert len(rms_c) == 1 and rms_c[0] == pytest.approx(expected, rel=cg.CHECK_RTOL)
    compiled = cg.run_example(exe, 1)[0]  # the compiled-in table: another trial
    assert compiled == pytest.approx(no_package.rms_sampled_rad, rel=cg.CHECK_RTOL)
    assert abs(rms_c[0] - compiled) > 1e-3 * compiled
    assert rms_c[0] < 1e-3  # it tracks: well below trial 1 (1.7e-3 rad)
    short = tmp_path / "short.bin"
    short.write_bytes(table.read_bytes()[:-8])
    bad = subprocess.run([str(exe), "--u-l", str(short)], capture_output=True, text=True)
    assert bad.returncode == 2 and "expected 12002" in bad.stderr
    with pytest.raises(InputError, match="continuous=True and a u_l_table"):
        cg.run_example(exe, continuous=True, u_l_table=table)


def test_trial_log_holds_the_trials_measurements(spec_no, no_package, no_example, tmp_path):
    """`--log`: e, de and u_l of the trial are those of the Python sampled-data loop; tau_hat
    is the observer's estimate, checked against the torque it went into,
    tau = u_b + u_l - tau_hat (painting: no saturation), u_b computed independently."""
    from rcopt.arms import model_arm
    from rcopt.controller import computed_torque_function
    from rcopt.learning.table import read_trial_log, write_u_l_table

    loop = no_package.loop
    u_l = loop.law.learning_input(no_package.v)
    exe = no_example
    table = write_u_l_table(tmp_path / "u_l.bin", u_l)
    rms = cg.run_example(exe, u_l_table=table, log=tmp_path / "trial.bin")[0]
    log = read_trial_log(tmp_path / "trial.bin", no_package.n_samples, spec_no.n_joints)
    py = loop.run_trial(u_l)
    assert rms == pytest.approx(py.rms_rad, rel=cg.CHECK_RTOL)
    np.testing.assert_allclose(log.e, py.e, rtol=0, atol=1e-12)
    np.testing.assert_allclose(log.de, py.de, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(log.u_l, u_l)
    fb = computed_torque_function(model_arm(spec_no)).map(loop.n_steps)
    u_b = np.asarray(fb(py.q[:-1].T, py.dq[:-1].T, loop.q_r[:-1].T, loop.dq_r[:-1].T,
                        loop.ddq_r[:-1].T, spec_no.controller.Kp, spec_no.controller.Kd)).T
    np.testing.assert_allclose(log.tau_hat[:-1], u_b + u_l[:-1] - py.tau, rtol=0, atol=1e-9)
    assert np.max(np.abs(log.tau_hat)) > 1.0  # an estimate, not zeros
    with pytest.raises(InputError, match="a log but no u_l_table"):
        cg.run_example(exe, log=tmp_path / "x.bin")
    with pytest.raises(InputError, match=r"96016 bytes; expected 384064, the tables e, de, u_l"):
        read_trial_log(table, no_package.n_samples, spec_no.n_joints)


@needs_cc
def test_host_loop_with_the_pd_law_is_the_in_c_update(package, example, tmp_path):
    """The table path with the PD law's update on the host gives the trials of the PD law's
    own C update (`./rcopt_example 3`, rcopt_ilc_update) to 1e-9: the two paths are one law."""
    from rcopt.learning import PDLaw
    from rcopt.learning.table import state_of_table

    law = PDLaw(ilc=package.loop.law)
    u_l = package.loop.law.learning_input(package.v)
    host = cg.learn_on_host(example, law, state_of_table(law, u_l), 3, tmp_path)
    np.testing.assert_allclose(host.rms_rad, cg.run_example(example, 3), rtol=1e-9)
    assert host.update_s.shape == (3,)


def test_host_loop_with_the_norm_optimal_law_learns_on_the_target(no_package, no_example,
                                                                  no_law, tmp_path):
    """The deployed loop of a model-based law: the norm-optimal update on the host from the
    target's logged trials, each new u_l loaded with rcopt_set_feedforward. From the
    compiled-in u_l (learned in the continuous-time simulation, 9.4e-5 rad in the sampled
    loop) two host updates bring the sampled-data trial below 1e-7 rad, under the PD law's
    trial-80 error there (6.6e-7 rad, docs/codegen.md)."""
    from rcopt.learning.table import state_of_table

    u_l = no_package.loop.law.learning_input(no_package.v)
    host = cg.learn_on_host(no_example, no_law, state_of_table(no_law, u_l), 3, tmp_path)
    assert host.rms_rad[0] == pytest.approx(no_package.rms_sampled_rad, rel=cg.CHECK_RTOL)
    assert host.rms_rad[1] < 0.05 * host.rms_rad[0]
    assert host.rms_rad[2] < 1e-7


@pytest.mark.slow  # a norm-optimal package of 3 trials and 3 host updates (about 20 s)
@needs_cc
def test_docs_host_loop_example_runs(tmp_path):
    """The Python block of docs/codegen.md's "A model-based law on the target" runs and
    prints what the doc says: the deployed trial falls below 1e-7 rad by trial 3."""
    import sys

    text = (ROOT / "docs" / "codegen.md").read_text()
    section = text[text.index("## A model-based law on the target"):]
    block = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    done = subprocess.run([sys.executable, "-c", block], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    rms = [float(x) for x in re.findall(r"RMS error (\S+) rad", done.stdout)]
    assert len(rms) == 3 and rms[2] < 1e-7 < rms[0]


def test_doctests():
    import doctest

    import rcopt.sampled_loop

    for module in (cg_package, rcopt.sampled_loop):
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert result.failed == 0 and result.attempted > 0, module.__name__

