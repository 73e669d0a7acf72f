"""Tests of rcopt.simulation: the compiled closed-loop rollout and the trial loop.

Oracles: agreement with independent implementations of the same workload
(benchmarks/ilc_numpy_rk4.py, ilc_scipy_baseline.py, ilc_c_loop.py), invariants of the result
(percent = 100 RMS / range, saturation respected), and the acceptance lines of issue 4
(painting converges to a tenth, a diverging gain stops early, outputs written atomically).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import rcopt.simulation as sim
from rcopt import _native
from rcopt.errors import DivergenceError, InputError, OutputExistsError
from rcopt.problem import load_problem
from rcopt.scenario import base_motion_expr, disturbance_expr, tabulate
from rcopt.simulation import simulate, write_outputs

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
REFERENCE_TOML = BENCH / "ilc_reference.toml"
PAINTING_TOML = ROOT / "rcopt" / "problems" / "painting.toml"


def _bench_module(name: str):
    sys.path.insert(0, str(BENCH))
    try:
        return __import__(name)
    finally:
        sys.path.remove(str(BENCH))


@pytest.fixture(scope="module")
def ref_spec():
    return load_problem(REFERENCE_TOML)


@pytest.fixture(scope="module")
def ref_result(ref_spec):
    """The reference workload, all 80 trials (about 0.3 s compiled)."""
    return simulate(ref_spec, progress=False)


def short_spec(spec, duration_s: float = 0.25, **ilc):
    """The reference workload shortened to two moves of ``duration_s`` each."""
    jp = dataclasses.replace(spec.joint_path, segment_durations_s=(duration_s, duration_s))
    out = dataclasses.replace(spec, joint_path=jp)
    if ilc:
        out = dataclasses.replace(out, ilc=dataclasses.replace(spec.ilc, **ilc))
    return out


# ------------------------------------------------------------------------------------------
# Acceptance: agreement with independent implementations of the reference workload
# ------------------------------------------------------------------------------------------


def test_reference_toml_is_the_issue_workload(ref_spec):
    s = ref_spec
    assert s.plant.parameters(s.robot).masses == (5.0, 3.0)
    assert s.robot.masses == (5.5, 2.7)
    assert s.robot.lengths == (1.0, 1.0) and s.robot.com == (1.0, 1.0)
    assert s.robot.inertias == (0.0, 0.0) and s.robot.friction is None
    fr = s.plant.friction
    assert fr.coulomb_torque == (0.5, 0.5) and fr.smoothing_velocity == (0.01, 0.01)
    assert fr.breakaway_torque is None and fr.viscous_coefficient == (0.0, 0.0)
    # d(t) = [2 sin(2 pi 0.5 t) + 1, 1.5 cos(2 pi 0.7 t)] enters as tau_d = -d(t).
    t = np.linspace(0, 4, 101)
    d = np.stack([2 * np.sin(np.pi * t) + 1, 1.5 * np.cos(1.4 * np.pi * t)], axis=1)
    assert np.allclose(tabulate(disturbance_expr, s, t), -d, atol=1e-14)
    assert s.controller.Kp == (100.0, 100.0) and s.controller.Kd == (20.0, 20.0)
    assert s.observer.form == "B" and s.observer.gain == (20.0, 20.0)
    assert (s.ilc.form, s.ilc.kp, s.ilc.kd) == ("scaled", (5.0, 5.0), (0.5, 0.5))
    assert s.ilc.Delta_s == 0.01
    assert s.ilc.q_filter_cutoff_hz is None and s.ilc.iterations == 80
    assert s.simulation.sample_time_s == 0.001 and s.duration_s == 4.0
    assert tabulate(base_motion_expr, s, t) is None and s.plant.noise_torque_std == (0.0, 0.0)


def test_agrees_with_numpy_rk4_to_1e_10(ref_result):
    """Acceptance: the same equations in a plain numpy RK4 loop, 3 trials, 1e-10 relative."""
    oracle = _bench_module("ilc_numpy_rk4").run(3)
    rms = np.asarray(oracle["rms_per_trial"])
    assert np.allclose(ref_result.rms_rad[:3], rms, rtol=1e-10, atol=0)


def test_agrees_with_scipy_baseline_to_its_tolerance(ref_result):
    """Acceptance: solve_ivp RK45 (rtol 1e-6, atol 1e-8). Trial 1 (u_l = 0, smooth right-hand
    side) agrees to 10 rtol; later trials carry the baseline's own error from stepping over
    the 4000 jumps of the held u_l (documented in the baseline: about 3e-5 in dq), so 1e-4."""
    base = _bench_module("ilc_scipy_baseline").run(3)
    rms = np.asarray(base["rms_per_trial"])
    rel = np.abs(ref_result.rms_rad[:3] / rms - 1)
    assert rel[0] < 10 * base["rtol"]
    assert np.all(rel < 1e-4)


def test_agrees_with_c_loop_over_80_trials(ref_result):
    mod = _bench_module("ilc_c_loop")
    if mod.find_compiler() is None:
        pytest.skip("no C compiler")
    rms = np.asarray(mod.run(80)["rms_per_trial"])
    assert np.allclose(ref_result.rms_rad, rms, rtol=1e-10, atol=0)


@pytest.mark.slow
def test_at_least_50x_faster_than_scipy_baseline(ref_spec):
    """Acceptance (speed), measured in this process: 80 compiled trials against the scipy
    baseline's cost per trial times 80. Its first trials are its cheapest (the held u_l has no
    jumps yet), so extrapolating from 2 trials understates the real ratio (about 300x)."""
    base = _bench_module("ilc_scipy_baseline").run(2)
    ours = min(simulate(ref_spec, progress=False).wall_s for _ in range(2))
    assert base["per_trial_s"] * 80 / ours >= 50


@pytest.mark.slow
def test_benchmark_compare_side_by_side():
    """The full comparison of benchmarks/ilc_reference.py --compare (about 90 s)."""
    out = _bench_module("ilc_reference").compare(80, repeat=5)
    assert out["speedup_vs_scipy"] >= 50
    assert out["max_rel_rms_diff_vs_c_loop"] < 1e-10
    assert out["ratio_to_c_loop"] < 3  # goal 1.5; measured about 1 (docs/benchmarks.md)


def test_reference_workload_learns(ref_result):
    r = ref_result
    assert r.n_trials == 80 and r.rms_rad.shape == (80,)
    assert r.rms_rad[-1] < 0.1 * r.rms_rad[0]
    assert r.backend == ("compiled" if _native.find_compiler() else "vm")


# ------------------------------------------------------------------------------------------
# Result object
# ------------------------------------------------------------------------------------------


def test_result_metrics_are_consistent(ref_result):
    r = ref_result
    last = r.last
    e = last.e
    assert last.trial == 80 and r.first.trial == 1
    assert np.isclose(r.rms_rad[-1], np.sqrt(np.mean(np.sum(e**2, axis=1))), rtol=1e-12)
    assert np.allclose(r.rms_joint_rad[-1], np.sqrt(np.mean(e**2, axis=0)), rtol=1e-12)
    assert np.allclose(r.peak_error_rad[-1], np.abs(e).max(axis=0), rtol=1e-14)
    assert np.allclose(r.rms_torque_Nm[-1], np.sqrt(np.mean(last.tau**2, axis=0)), rtol=1e-12)
    assert np.allclose(
        r.observer_error_peak_Nm[-1], np.abs(last.observer_error).max(axis=0), rtol=1e-14
    )
    span = np.ptp(last.q_r, axis=0)
    assert np.allclose(r.range_of_motion_rad, span) and np.allclose(span, [1.0, 0.8])
    assert np.allclose(r.rms_percent, 100 * r.rms_joint_rad / span)
    assert last.t.shape == (4001,) and last.q.shape == (4001, 2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.n_trials = 3  # type: ignore[misc]
    with pytest.raises(ValueError):
        r.rms_rad[0] = 0.0
    m = json.loads(json.dumps(r.metrics()))
    assert len(m["rms_rad"]) == 80 and m["rms_ratio_last_first"] < 0.1


def test_reference_as_arrays_gives_the_same_trial(ref_spec):
    from rcopt.trajectory import reference_for

    spec = short_spec(ref_spec)
    ref = reference_for(spec)
    h = spec.simulation.sample_time_s
    t_half = np.arange(2 * round(spec.duration_s / h) + 1) * (0.5 * h)
    arrays = tuple(ref(t_half, nu) for nu in range(3))
    a = simulate(spec, iterations=2, progress=False)
    b = simulate(spec, iterations=2, progress=False, reference=arrays)
    assert np.array_equal(a.rms_rad, b.rms_rad)
    with pytest.raises(InputError, match="half-step grid"):
        simulate(spec, iterations=1, progress=False, reference=tuple(x[::2] for x in arrays))


def test_vm_backend_matches_compiled(ref_spec):
    spec = short_spec(ref_spec)
    a = simulate(spec, iterations=3, progress=False, backend="compiled")
    b = simulate(spec, iterations=3, progress=False, backend="vm")
    assert a.backend == "compiled" and b.backend == "vm"
    assert np.allclose(a.rms_rad, b.rms_rad, rtol=1e-12, atol=0)


def test_unrolled_loop_body_is_bit_identical(ref_spec):
    from rcopt.dynamics import arm_from_parameters

    plant = arm_from_parameters(ref_spec.plant.parameters(ref_spec.robot))
    model = arm_from_parameters(ref_spec.robot.parameters())
    N = 101  # 33 blocks of 3 steps and a tail of 2
    rng = np.random.default_rng(4)
    held = 0.1 * rng.normal(size=(4, N + 1))
    stages = 0.1 * rng.normal(size=(N, 24))
    params = np.array([100, 100, 20, 20, 20, 20.0])
    outs = []
    for K in (1, 3):
        r = sim.ClosedLoopRollout(
            plant, model, observer_form="B", n_steps=N, sample_time_s=1e-3, steps_per_call=K,
            backend="vm",
        )
        outs.append(r.run(np.zeros(6), held, stages, params))
    for a, b in zip(*outs, strict=True):
        assert np.array_equal(a, b)


def test_chunked_trial_is_bit_identical_to_one_call(ref_spec):
    """A trial run in calls of at most C steps (the state and metrics carried over) is the
    trial run in one call, bit for bit: 101 steps as 4 chunks of 25 and a tail of 1, and as
    3 chunks of 30 and a tail of 11, with K = 2 unrolled steps inside."""
    from rcopt.dynamics import arm_from_parameters

    plant = arm_from_parameters(ref_spec.plant.parameters(ref_spec.robot))
    model = arm_from_parameters(ref_spec.robot.parameters())
    N = 101
    rng = np.random.default_rng(5)
    held = 0.1 * rng.normal(size=(4, N + 1))
    stages = 0.1 * rng.normal(size=(N, 24))
    params = np.array([100, 100, 20, 20, 20, 20.0])
    outs = []
    for C, K in ((1000, 1), (25, 1), (30, 2)):
        r = sim.ClosedLoopRollout(plant, model, observer_form="B", n_steps=N,
                                  sample_time_s=1e-3, steps_per_chunk=C, steps_per_call=K,
                                  backend="vm")
        assert (r.chunk is None) == (C >= N)
        outs.append(r.run(np.zeros(6), held, stages, params))
    for other in outs[1:]:
        for a, b in zip(outs[0], other, strict=True):
            assert np.array_equal(a, b)


def test_long_trial_builds_functions_of_at_most_one_chunk(ref_spec):
    """Issue 11 item 9: a 120 s trial (120000 steps) used to build one mapaccum over all
    steps (1.9 GB, 25 s); now the compiled functions take at most STEPS_PER_CHUNK steps."""
    from rcopt.dynamics import arm_from_parameters

    arm = arm_from_parameters(ref_spec.robot.parameters())
    r = sim.ClosedLoopRollout(arm, arm, observer_form="A", n_steps=120_000, sample_time_s=1e-3,
                              backend="vm")
    C = sim.STEPS_PER_CHUNK
    assert r.chunk.size2_in(r.chunk.index_in("stages")) == C
    assert r.tail.size2_in(r.tail.index_in("stages")) == 120_000 - 23 * C
    assert r._n_chunks == 23


def test_no_compiler_falls_back_to_vm_with_one_warning(ref_spec, monkeypatch):
    spec = short_spec(ref_spec, 0.05)
    monkeypatch.setattr(_native, "find_compiler", lambda: None)
    monkeypatch.setattr(sim, "_VM_WARNED", False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r1 = simulate(spec, iterations=1, progress=False)
        r2 = simulate(spec, iterations=1, progress=False)
    vm_warnings = [w for w in caught if "virtual machine" in str(w.message)]
    assert len(vm_warnings) == 1 and r1.backend == r2.backend == "vm"
    with pytest.raises(sim.CompilerNotFoundError):
        simulate(spec, iterations=1, progress=False, backend="compiled")


def test_cli_shows_the_no_compiler_warning_as_one_rcopt_line(tmp_path, monkeypatch, capsys):
    from rcopt.cli import main

    task = _variant_toml(tmp_path, "ok")
    monkeypatch.setattr(_native, "find_compiler", lambda: None)
    monkeypatch.setattr(sim, "_VM_WARNED", False)
    assert main(["simulate", "--task", str(task), "--iterations", "1", "--out",
                 str(tmp_path / "run")]) == 0
    err = capsys.readouterr().err.splitlines()
    warned = [x for x in err if "virtual machine" in x]
    assert warned == [
        "rcopt simulate: warning: no C compiler was found; the rollout runs on CasADi's virtual "
        "machine, about 10-100x slower than compiled. Install gcc or set $CC."
    ]
    assert not [x for x in err if "RuntimeWarning" in x or "simulation.py" in x]


def test_compiled_rollout_is_cached_by_content_hash(ref_spec, tmp_path, monkeypatch):
    if _native.find_compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("RCOPT_CACHE_DIR", str(tmp_path))
    spec = short_spec(ref_spec, 0.05)
    simulate(spec, iterations=1, progress=False)
    libs = sorted(tmp_path.glob("rcopt_rollout_*.so"))
    assert len(libs) == 1
    mtime = libs[0].stat().st_mtime_ns
    simulate(spec, iterations=1, progress=False)
    assert sorted(tmp_path.glob("rcopt_rollout_*.so")) == libs
    assert libs[0].stat().st_mtime_ns == mtime
    # other code (here: another step count) -> another file
    simulate(short_spec(ref_spec, 0.06), iterations=1, progress=False)
    assert len(list(tmp_path.glob("rcopt_rollout_*.so"))) == 2
    assert not list(tmp_path.glob("*.tmp")) and not list(tmp_path.glob("*.so.*"))


def _learned_by_hand(spec, first, setup):
    """u_l of trial 2 from trial 1's recorded errors, the law of ERRATA 3 written out:
    v_2(t_k) = Q[kp e_1(t_{k+delta}) + kd de_1(t_{k+delta})] (index held at the last sample),
    Q the zero-phase filter as its dense matrix, u_l = M_n(q_r(t_k)) v_2 (scaled form)."""
    from rcopt.ilc import q_filter_matrix

    h = spec.simulation.sample_time_s
    delta = round(spec.ilc.Delta_s / h)
    n_samples = first.e.shape[0]
    ahead = np.minimum(np.arange(n_samples) + delta, n_samples - 1)
    v = np.asarray(spec.ilc.kp) * first.e[ahead] + np.asarray(spec.ilc.kd) * first.de[ahead]
    if spec.ilc.q_filter_cutoff_hz is not None:
        v = q_filter_matrix(n_samples, spec.ilc.q_filter_cutoff_hz, h) @ v
    if spec.ilc.form == "torque":
        return v
    M = [np.asarray(setup.model.M(q)) for q in setup.q_r]
    return np.stack([Mk @ vk for Mk, vk in zip(M, v, strict=True)])


def _feedback_by_hand(spec, sig, setup):
    """u_b = M_n(q)(ddq_r + Kd de + Kp e) + C_n dq + g_n + f_n on the recorded samples."""
    Kp, Kd = np.asarray(spec.controller.Kp), np.asarray(spec.controller.Kd)
    a = setup.ddq_r + Kd * sig.de + Kp * sig.e
    idyn = setup.model.inverse_dynamics.map(sig.q.shape[0])
    return np.asarray(idyn(sig.q.T, sig.dq.T, a.T)).T


def test_observer_off_torque_form_and_q_filter(ref_spec):
    """The variants the problem file allows: no observer (tau_hat = 0), the learning law in
    torque units, and a Q-filter. Oracle: the learning law applied by hand to the recorded
    errors of trial 1 is the u_l of trial 2, and the recorded torque is u_b + u_l - tau_hat
    with u_b computed by hand from the recorded motion (no saturation here)."""
    from rcopt.trial import trial_setup

    spec = short_spec(ref_spec, 0.5)
    no_obs = dataclasses.replace(spec, observer=dataclasses.replace(spec.observer, enabled=False))
    torque = dataclasses.replace(
        spec, ilc=dataclasses.replace(spec.ilc, form="torque", kp=(50.0, 20.0), kd=(5.0, 2.0))
    )
    filtered = dataclasses.replace(
        spec, ilc=dataclasses.replace(spec.ilc, q_filter_cutoff_hz=20.0)
    )
    for variant, says in ((no_obs, "scaled form"), (torque, "N m/rad"),
                          (filtered, "Q-filter at 20 Hz")):
        setup = trial_setup(variant)
        r = simulate(variant, iterations=2, progress=False, setup=setup)
        assert says in r.learning
        assert np.all(r.first.u_l == 0.0)
        u_l = _learned_by_hand(variant, r.first, setup)
        assert np.max(np.abs(r.last.u_l - u_l)) <= 1e-9 * np.max(np.abs(u_l))
        for sig in (r.first, r.last):
            u_b = _feedback_by_hand(variant, sig, setup)
            assert np.max(np.abs(sig.u_b - u_b)) <= 1e-9 * np.max(np.abs(u_b))
            assert np.allclose(sig.tau, sig.u_b + sig.u_l - sig.tau_hat, rtol=0, atol=1e-9)
    r = simulate(no_obs, iterations=1, progress=False)
    assert np.all(r.first.tau_hat == 0.0)
    assert np.allclose(r.observer_error_rms_Nm[0], np.sqrt(np.mean(r.first.tau_d**2, axis=0)))


def test_unwritable_cache_dir_falls_back_to_temp(ref_spec, tmp_path, monkeypatch):
    if _native.find_compiler() is None:
        pytest.skip("no C compiler")
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("RCOPT_CACHE_DIR", str(blocker / "cache"))
    with pytest.warns(RuntimeWarning, match="unusable"):
        r = simulate(short_spec(ref_spec, 0.05), iterations=1, progress=False)
    assert r.backend == "compiled"


def test_torque_saturation_is_respected(ref_spec):
    spec = short_spec(ref_spec)
    limit = (60.0, 20.0)
    spec = dataclasses.replace(
        spec, controller=dataclasses.replace(spec.controller, torque_limit=limit)
    )
    r = simulate(spec, iterations=2, progress=False)
    for sig in (r.first, r.last):
        assert np.all(np.abs(sig.tau) <= np.asarray(limit) + 1e-12)
    assert np.isclose(np.abs(r.first.tau[:, 0]).max(), 60.0)


def test_noise_is_seeded_and_new_every_trial(ref_spec):
    spec = short_spec(ref_spec)
    plant = dataclasses.replace(spec.plant, noise_torque_std=(0.5, 0.5), seed=3)
    spec = dataclasses.replace(spec, plant=plant)
    no_learning = dataclasses.replace(spec.ilc, kp=(0.0, 0.0), kd=(0.0, 0.0))
    spec = dataclasses.replace(spec, ilc=no_learning)
    a = simulate(spec, iterations=2, progress=False)
    b = simulate(spec, iterations=2, progress=False)
    assert np.array_equal(a.rms_rad, b.rms_rad)
    assert a.rms_rad[0] != a.rms_rad[1]  # no learning, so only the noise differs


def test_progress_bar_is_silent_off_a_terminal(ref_spec, capsys):
    simulate(short_spec(ref_spec, 0.05), iterations=2, progress=True)
    assert capsys.readouterr().err == ""


def test_build_is_announced_on_a_terminal(ref_spec, monkeypatch, capsys):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    simulate(short_spec(ref_spec, 0.05), iterations=1, progress=True)
    err = capsys.readouterr().err
    assert "building the rollout of 100 steps (0.1 s at h = 0.001 s)..." in err
    assert err.index("building") < err.index("rollout built in") < err.index("trial 1/1")
    simulate(short_spec(ref_spec, 0.05), iterations=1, progress=False)
    assert capsys.readouterr().err == ""


def test_progress_bar_on_a_terminal(monkeypatch, capsys):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    bar = sim._Progress(4, True)
    bar.update(2, 1e-3)
    bar.close()
    err = capsys.readouterr().err
    assert "trial 2/4" in err and err.endswith("\n")


# ------------------------------------------------------------------------------------------
# Acceptance: painting converges, divergence stops early
# ------------------------------------------------------------------------------------------


def test_painting_rms_falls_to_a_tenth():
    spec = load_problem(PAINTING_TOML)
    r = simulate(spec, progress=False)
    assert r.n_trials == spec.ilc.iterations == 80
    assert r.rms_rad[-1] <= 0.1 * r.rms_rad[0]
    assert np.all(np.isfinite(r.rms_rad))


def test_diverging_gain_stops_early_naming_trial_and_gain(ref_spec):
    # ERRATA 3: with delta = 1 the iteration converges only for 0 < kd h + kp h^2/2 < 2;
    # kd = 5000 1/s gives h1 = 5, |1 - h1| = 4: the error grows about 4x per trial.
    spec = short_spec(ref_spec, 0.5, kd=(5000.0, 5000.0), Delta_s=0.001, iterations=40)
    with pytest.raises(DivergenceError) as info:
        simulate(spec, progress=False)
    err = info.value
    assert 1 < err.trial < 40
    msg = str(err)
    assert f"trial {err.trial} of 40" in msg and "5000" in msg and "kd" in msg
    partial = err.result
    assert partial.n_trials == err.trial and partial.last.trial == err.trial
    assert not np.isfinite(partial.rms_rad[-1]) or (
        partial.rms_rad[-1] > spec.ilc.divergence_factor * partial.rms_rad[0]
    )


def test_first_trial_blowing_up_points_at_the_feedback_not_the_learning(ref_spec):
    """Kd h = 50 is far outside RK4's region: trial 1 blows up before any learning update."""
    spec = short_spec(ref_spec, 0.05)
    spec = dataclasses.replace(spec, controller=dataclasses.replace(spec.controller,
                                                                    Kd=(5e4, 5e4)))
    with pytest.raises(DivergenceError) as info:
        simulate(spec, iterations=3, progress=False)
    msg = str(info.value)
    assert info.value.trial == 1 and info.value.result.n_trials == 1
    assert "before any learning update" in msg and "lower kp/kd" not in msg
    assert "[controller].Kp" in msg and "Kd = [50000.0, 50000.0]" in msg
    assert "[observer]" in msg and "[simulation].sample_time_s = 0.001 s" in msg


def test_non_integer_step_count_is_rejected(ref_spec):
    spec = dataclasses.replace(
        ref_spec, simulation=dataclasses.replace(ref_spec.simulation, sample_time_s=0.0007)
    )
    with pytest.raises(InputError, match="whole number of steps"):
        simulate(spec, iterations=1, progress=False)


# ------------------------------------------------------------------------------------------
# Outputs
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_result(ref_spec):
    return simulate(short_spec(ref_spec, 0.05), iterations=2, progress=False)


def test_write_outputs(small_result, tmp_path):
    out = write_outputs(small_result, tmp_path / "run")
    assert sorted(p.name for p in out.iterdir()) == [".rcopt-output", "last_trial.csv",
                                                     "metrics.json"]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["n_trials"] == 2
    header = (out / "last_trial.csv").read_text().splitlines()[0].split(",")
    data = np.loadtxt(out / "last_trial.csv", delimiter=",", skiprows=1)
    assert header[0] == "t_s" and data.shape == (101, len(header))
    assert np.allclose(data[:, header.index("e1_rad")], small_result.last.e[:, 0], rtol=1e-15)
    # an existing empty folder is fine
    (tmp_path / "empty").mkdir()
    write_outputs(small_result, tmp_path / "empty")
    assert (tmp_path / "empty" / "metrics.json").exists()


def test_write_outputs_never_destroys_existing_files(small_result, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("old results")
    with pytest.raises(OutputExistsError, match="exists and is not empty"):
        write_outputs(small_result, out)
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    assert (out / "keep.txt").read_text() == "old results"
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # no temporary folder left behind


# ------------------------------------------------------------------------------------------
# Command line
# ------------------------------------------------------------------------------------------


def _variant_toml(tmp_path: Path, name: str, kd: str = "0.5") -> Path:
    text = REFERENCE_TOML.read_text()
    text = text.replace("segment_durations_s = [2.0, 2.0]", "segment_durations_s = [0.5, 0.5]")
    text = text.replace("kd = 0.5", f"kd = {kd}").replace("Delta_s = 0.010", "Delta_s = 0.001")
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def test_cli_simulate_writes_outputs(tmp_path, capsys):
    from rcopt.cli import main

    task = _variant_toml(tmp_path, "ok")
    out = tmp_path / "run"
    code = main(["simulate", "--task", str(task), "--iterations", "3", "--out", str(out)])
    text = capsys.readouterr().out
    assert "RMS error trial 3" in text and f"wrote {out}" in text
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["n_trials"] == 3
    # exit 1 (written all the same) when the last trial is above [ilc].converged_ratio x first
    assert code == (0 if metrics["rms_rad"][-1] <= 0.1 * metrics["rms_rad"][0] else 1)
    assert (out / "last_trial.csv").exists()
    # a second run into the same folder is refused and changes nothing
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert main(["simulate", "--task", str(task), "--iterations", "2", "--out", str(out)]) == 2
    assert "exists and is not empty" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_cli_diverging_gain_exits_2_and_loses_nothing(tmp_path, capsys):
    from rcopt.cli import main

    ok = _variant_toml(tmp_path, "ok")
    bad = _variant_toml(tmp_path, "bad", kd="5000.0")
    first = tmp_path / "first"
    assert main(["simulate", "--task", str(ok), "--iterations", "2", "--out", str(first)]) in (
        0, 1)  # 0 converged, 1 not yet: written either way (the verdict: the test above)
    capsys.readouterr()
    saved = {p.name: p.read_bytes() for p in first.iterdir()}
    second = tmp_path / "second"
    code = main(["simulate", "--task", str(bad), "--iterations", "40", "--out", str(second)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("rcopt simulate: error:") and err.count("\n") == 1
    assert "diverged at trial" in err and "of 40" in err and "kd = [5000.0, 5000.0]" in err
    assert not second.exists()
    assert {p.name: p.read_bytes() for p in first.iterdir()} == saved
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml", "first", "ok.toml"]


def test_docstring_examples_run():
    import doctest

    import rcopt.simulation as module

    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 2 and result.failed == 0


# -- the plant condition's cover, checked on every trial (issue 16) ----------------------------


class _Drift:
    """A test law (rcopt.learning.LearningLaw): a constant torque on joint 2 that grows by
    ``step`` N m per trial, so the arm's theta2 error grows trial after trial."""

    def __init__(self, step: float) -> None:
        self.step = step

    def initial_state(self, n_samples: int):
        return (0, n_samples)

    def learning_input(self, state):
        i, n = state
        u = np.zeros((n, 2))
        u[:, 1] = i * self.step
        return u

    def update(self, state, trial):
        return (state[0] + 1, state[1])

    def describe_gains(self) -> str:
        return f"drift {self.step:g} N m per trial"


@pytest.fixture(scope="module")
def short_painting():
    from rcopt.trial import trial_setup

    spec = load_problem(PAINTING_TOML)
    return spec, trial_setup(spec, None, 0.2)


def test_every_trial_is_checked_against_the_cover_and_the_first_to_leave_is_named(
        short_painting):
    """A law that pushes theta2 further below the reference each trial: the trials stay in
    the 0.1 rad cover; with a cover half as wide as the last trial's overshoot past the
    reference's lowest theta2, a later trial leaves it, and the check says which, where, and
    that the proof covers the trials before it. Oracles: cover_exit on the kept last trial,
    the largest error recomputed from it, the first trial's own overshoot (none)."""
    spec, setup = short_painting
    wide = sim.trial_cover(setup)  # 0.1 rad
    res = simulate(spec, setup=setup, iterations=5, progress=False, backend="vm",
                   law=_Drift(-3.0), cover=wide)
    cc = res.cover_check
    assert cc is not None and cc.trials == 5 and cc.first_left is None and cc.n_left == 0
    assert cc.covered_trials == 5 and cc.line().startswith("all 5 trials stayed in")
    assert cc.largest_error_rad == pytest.approx(
        np.max(np.abs(res.last.e[:, 1])), rel=1e-12)  # the drift grows: the last is largest
    low = setup.reference_half[0][:, 1].min()
    over_first, over_last = low - res.first.q[:, 1].min(), low - res.last.q[:, 1].min()
    assert over_first <= 0 < 0.005 < over_last < 0.1
    tight = sim.trial_cover(setup, margin_rad=0.5 * over_last)
    res = simulate(spec, setup=setup, iterations=5, progress=False, backend="vm",
                   law=_Drift(-3.0), cover=tight)
    cc = res.cover_check
    assert cc.first_left is not None and 1 < cc.first_left < 5
    k = cc.first_left
    assert cc.covered_trials == k - 1 and cc.n_left == 5 - k + 1  # the drift only grows
    assert cc.left_theta2_rad < tight.theta2_min_rad + 1e-3 and cc.left_error_rad > 0
    assert f"trial {k} of 5 left the plant condition's trial cover" in cc.line()
    assert (f"covers trials 1..{k - 1}" if k > 2 else "covers trial 1 only") in cc.line()
    assert (f"nor the trials after it ({k + 1}..5)" if k < 4 else "nor trial 5 after it"
            ) in cc.line()
    assert sim.cover_exit(tight, res.last.q, res.last.dq, setup.sample_time_s) is not None
    assert sim.cover_exit(tight, res.first.q, res.first.dq, setup.sample_time_s) is None
    m = res.metrics()["trial_cover"]
    assert m["first_left"] == k and m["covered_trials"] == k - 1 and m["text"] == cc.line()
    assert f"trial {k} of 5 left the plant condition's trial cover" in res.summary()


def test_the_pd_law_is_not_checked_and_a_model_based_law_is(short_painting):
    """The PD law has no proof over a cover: nothing checked, no line, metrics null. The
    fixed-step gradient law's plant condition is proven over the trial cover: its trials are
    checked by default (painting's trials stay well inside: theta2 error ~1e-3 rad)."""
    spec, setup = short_painting
    res = simulate(spec, setup=setup, iterations=2, progress=False, backend="vm")
    assert res.cover_check is None and res.metrics()["trial_cover"] is None
    assert "cover" not in res.summary()
    g = dataclasses.replace(spec, ilc=dataclasses.replace(spec.ilc, law="gradient",
                                                          norm_iterations=10))
    gsetup = dataclasses.replace(setup, spec=g)
    res = simulate(g, setup=gsetup, iterations=2, progress=False, backend="vm")
    cc = res.cover_check
    assert cc is not None and cc.first_left is None and cc.trials == 2
    assert (cc.cover.theta2_min_rad, cc.cover.theta2_max_rad) == (
        sim.trial_cover(gsetup).theta2_min_rad, sim.trial_cover(gsetup).theta2_max_rad)
    assert cc.largest_error_rad < 0.01
    line = [ln for ln in res.summary().splitlines() if "cover" in ln]
    assert line == [cc.line()] and line[0].startswith("all 2 trials stayed in the plant")
    ls = dataclasses.replace(g, ilc=dataclasses.replace(g.ilc, step_rule="line-search"))
    law = sim.learning_law(dataclasses.replace(setup, spec=ls), backend="vm")
    assert sim.proven_cover(law, dataclasses.replace(setup, spec=ls)) is None  # no proof


def test_a_trial_that_blows_up_is_outside_the_cover():
    """cover_exit on samples that are not finite: outside (and no error from the radius)."""
    from rcopt.learning.plant_symbol import reference_cover

    q = np.stack([np.zeros(4), np.linspace(-1.0, -0.7, 4)], axis=1)
    c = reference_cover(q, np.zeros((4, 2)), 0.1, margin_rad=0.1)
    bad = q.copy()
    bad[2:] = np.nan
    assert sim.cover_exit(c, q, np.zeros((4, 2)), 0.1) is None
    assert sim.cover_exit(c, bad, bad, 0.1) == 2


def test_cover_exit_agrees_with_the_range_of_cos_at_every_sample():
    """cover_exit's shortcut (theta2 +- r inside the cover's interval) gives the first sample
    that ConfigurationCover.contains rejects, on seeded random trials near the cover's ends
    and beyond 2 pi (where cos comes back into range)."""
    from rcopt.learning.plant_symbol import reference_cover

    rng = np.random.default_rng(16)
    ref = np.stack([np.zeros(50), np.linspace(-2.0, -1.0, 50)], axis=1)
    c = reference_cover(ref, np.zeros((50, 2)), 0.1, margin_rad=0.05)
    hits = 0
    for _ in range(200):
        q = ref + rng.normal(0.0, 0.03, ref.shape)
        q[rng.integers(50), 1] += 2.0 * np.pi * rng.integers(-1, 2)
        dq = rng.normal(0.0, 1.0, ref.shape)
        r = 0.5 * 0.01 * np.max(np.abs(dq[:, 1]))
        naive = np.flatnonzero(~c.contains(q, r))
        assert sim.cover_exit(c, q, dq, 0.01) == (int(naive[0]) if naive.size else None)
        hits += naive.size > 0
    assert 20 < hits < 180  # both outcomes are exercised
