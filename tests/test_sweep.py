"""rcopt sweep: a study over an uncertainty set on a real Dask LocalCluster (processes).

The study is small (a 0.5 s out-and-back move, 3 trials, 6 samples over two ranges) so the
whole module stays well under a minute; the killed-worker and Ctrl-C tests are marked slow.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from rcopt.problem import load_problem
from rcopt.sweep import SweepSettings, dimensions, member_spec, run_sweep, write_sweep_outputs
from rcopt.sweep._space import to_values, unit_samples

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "benchmarks" / "ilc_reference.toml"

SET = """
[uncertainty]
mass_scale_min = [1.0, 0.9]
mass_scale_max = [1.0, 1.3]
friction_scale_min = [0.5, 1.0]
friction_scale_max = [2.0, 1.0]
seed = 3
"""


def _small(tmp_path: Path, extra: str = SET, name: str = "small.toml") -> Path:
    text = REFERENCE.read_text()
    text = text.replace("segment_durations_s = [2.0, 2.0]", "segment_durations_s = [0.25, 0.25]")
    path = tmp_path / name
    path.write_text(text + extra)
    return path


SETTINGS = SweepSettings(samples=6, iterations=3, worst_starts=1, search_rounds=1,
                         progress=False)


@pytest.fixture(scope="module")
def client():
    from dask.distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=40)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def study(tmp_path_factory, client):
    tmp = tmp_path_factory.mktemp("sweep")
    spec = load_problem(_small(tmp))
    return spec, run_sweep(spec, tmp / "a", SETTINGS, client=client)


def test_the_set_and_its_members(tmp_path):
    spec = load_problem(_small(tmp_path))
    dims, fixed = dimensions(spec)
    assert [d.name for d in dims] == ["mass_scale_2", "friction_scale_1"]
    assert fixed["mass_scale_1"] == 1.0 and fixed["friction_scale_2"] == 1.0
    u = unit_samples(2, 8, 3)
    assert np.array_equal(u[:5], unit_samples(2, 5, 3))  # a longer study extends a shorter one
    v = to_values(u, dims, distribution="uniform", sigmas=2.0)
    assert np.all((v >= [0.9, 0.5]) & (v <= [1.3, 2.0]))
    vn = to_values(u, dims, distribution="normal", sigmas=2.0)
    assert np.all((vn >= [0.9, 0.5]) & (vn <= [1.3, 2.0]))
    # a payload folded into the last link: M(q) and g(q) of link + point mass at its tip
    from rcopt.dynamics import arm_from_parameters

    values = {**fixed, "mass_scale_2": 1.1, "friction_scale_1": 2.0, "payload_kg": 0.5}
    member = member_spec(spec, values)
    arm = arm_from_parameters(member.plant.parameters(member.robot))
    m2, l1, l2 = 1.1 * 2.7, 1.0, 1.0
    q = np.array([0.3, -0.7])
    c2 = np.cos(q[1])
    # point masses m1 at l1 and m2 + 0.5 at l1 + l2 (com = lengths, no inertias)
    mt = m2 + 0.5
    M11 = 5.5 * l1**2 + mt * (l1**2 + l2**2 + 2 * l1 * l2 * c2)
    M12 = mt * (l2**2 + l1 * l2 * c2)
    np.testing.assert_allclose(np.asarray(arm.M(q)), [[M11, M12], [M12, mt * l2**2]],
                               rtol=1e-12)
    assert member.plant.friction.coulomb_torque == (1.0, 0.5)


def test_plant_inputs_dynamics_agree_with_the_arm():
    """The rollout's parametric plant equals the PlanarArm of the same numbers (two derivations
    of the same Lagrange model: Christoffel matrix vs Mdot v - dT/dq)."""
    import dataclasses

    from rcopt.dynamics import arm_from_parameters
    from rcopt.problem import problems_dir
    from rcopt.simulation import _plant_dynamics, plant_vector

    spec = load_problem(problems_dir() / "painting.toml")
    params = spec.plant.parameters(spec.robot)
    arm = arm_from_parameters(params)
    rng = np.random.default_rng(7)
    doubled = arm_from_parameters(dataclasses.replace(params, friction=tuple(
        dataclasses.replace(f, coulomb_torque=2 * f.coulomb_torque,
                            viscous_coefficient=2 * f.viscous_coefficient,
                            breakaway_torque=2 * f.breakaway_torque)
        for f in params.friction)))
    for moving in (False, True):
        fd = _plant_dynamics(arm, moving)
        for scale, ref in ((1.0, arm), (2.0, doubled)):
            theta = plant_vector(arm, [scale, scale])
            for _ in range(5):
                q, dq = rng.normal(size=2), rng.normal(size=2) * 0.05
                tau, base = rng.normal(size=2) * 20, rng.normal(size=5)
                if moving:
                    want = ref.forward_dynamics_base(q, dq, tau, base)
                    got = fd(q, dq, tau, base, theta)
                else:
                    want, got = ref.forward_dynamics(q, dq, tau), fd(q, dq, tau, theta)
                np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-12,
                                           atol=1e-12)


def test_one_rollout_for_all_plants_agrees_with_a_rollout_per_plant(tmp_path):
    from rcopt.errors import InputError
    from rcopt.simulation import simulate
    from rcopt.sweep._evaluate import StudyTask, _shared, evaluate_one
    from rcopt.sweep._study import study_key
    from rcopt.trajectory import reference_for

    spec = load_problem(_small(tmp_path))
    dims, fixed = dimensions(spec)
    task = StudyTask(key=study_key(spec, 3, "auto"), spec=spec, iterations=3, backend="auto")
    for s2, f1 in ((1.25, 0.6), (0.95, 1.9)):
        values = {**fixed, "mass_scale_2": s2, "friction_scale_1": f1}
        got = evaluate_one(task, values)["rms_rad"]
        want = simulate(member_spec(spec, values), reference=reference_for(spec), iterations=3,
                        progress=False).rms_rad
        np.testing.assert_allclose(got, want, rtol=1e-12)
    # a rollout with the plant compiled in cannot take a plant vector
    from rcopt.trial import trial_setup

    shared = _shared(task)
    setup = trial_setup(spec, shared.reference)
    with pytest.raises(InputError, match="plant_inputs=True"):
        from rcopt.simulation import ClosedLoopRollout

        fixed_plant = ClosedLoopRollout(setup.plant, setup.model, observer_form="B",
                                        n_steps=setup.n_steps, sample_time_s=1e-3, backend="vm")
        simulate(spec, setup=setup, rollout=fixed_plant, plant=np.ones(8), iterations=1,
                 progress=False)


SET_COM_SENSORS = """
[uncertainty]
com_offset_min_m = [-0.3, -0.2]
com_offset_max_m = [0.1, 0.0]
q_noise_std_min = [0.0, 0.0]
q_noise_std_max = [2e-4, 2e-4]
dq_noise_std_min = [0.0, 0.0]
dq_noise_std_max = [5e-3, 5e-3]
noise_torque_std_min = [0.0, 0.0]
noise_torque_std_max = [0.2, 0.2]
"""


@pytest.mark.parametrize("kind", ["com", "sensors"])
def test_com_offset_and_sensor_noise_are_rollout_inputs(tmp_path, kind):
    """A sample with a shifted centre of mass (or with sensor and torque noise) on the study's one
    rollout equals a plain simulation of the same plant, to 1e-12."""
    from rcopt.simulation import simulate
    from rcopt.sweep._evaluate import StudyTask, _shared, evaluate_one
    from rcopt.sweep._study import study_key
    from rcopt.trajectory import reference_for

    spec = load_problem(_small(tmp_path, extra=SET_COM_SENSORS, name="cs.toml"))
    dims, fixed = dimensions(spec)
    assert {d.stem for d in dims} == {"com_offset_m", "q_noise_std", "dq_noise_std",
                                      "noise_torque_std"}
    task = StudyTask(key=study_key(spec, 3, "auto"), spec=spec, iterations=3, backend="auto")
    if kind == "com":
        values = {**fixed, "com_offset_m_1": -0.25, "com_offset_m_2": -0.15,
                  "q_noise_std_1": 0.0, "q_noise_std_2": 0.0, "dq_noise_std_1": 0.0,
                  "dq_noise_std_2": 0.0, "noise_torque_std_1": 0.0, "noise_torque_std_2": 0.0}
    else:
        values = {**fixed, "com_offset_m_1": 0.0, "com_offset_m_2": 0.0,
                  "q_noise_std_1": 1e-4, "q_noise_std_2": 2e-4, "dq_noise_std_1": 4e-3,
                  "dq_noise_std_2": 1e-3, "noise_torque_std_1": 0.1, "noise_torque_std_2": 0.2}
    member = member_spec(spec, values)
    if kind == "com":
        assert member.plant.com == (0.75, 0.85)
    else:
        assert member.plant.sensors.q_noise_std == (1e-4, 2e-4)
    got = evaluate_one(task, values)["rms_rad"]
    assert _shared(task).rollout.layout.sensing  # the set has sensor noise: one rollout for all
    want = simulate(member, reference=reference_for(spec), iterations=3, progress=False).rms_rad
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)
    # the nominal plant gives other numbers: the parameter reaches the rollout
    nominal = {**values, **{k: 0.0 for k in values if k.startswith(
        ("com_offset", "q_noise", "dq_noise", "noise_torque"))}}
    assert abs(evaluate_one(task, nominal)["rms_rad"][-1] - got[-1]) > 1e-6 * got[-1]


def test_com_range_behind_the_joint_is_refused(tmp_path):
    from rcopt.errors import ProblemFileError

    bad = _small(tmp_path, extra="\n[uncertainty]\ncom_offset_min_m = [-1.2, 0.0]\n"
                 "com_offset_max_m = [0.0, 0.0]\n")
    with pytest.raises(ProblemFileError, match=r"com_offset_min_m = \[-1.2, 0.0\]; expected "
                       r"offsets >= -\[plant\].com \(joint 1"):
        load_problem(bad)
    bad = _small(tmp_path, extra="\n[uncertainty]\nq_noise_std_max = [1e-3, 1e-3]\n")
    with pytest.raises(ProblemFileError, match="q_noise_std_min too"):
        load_problem(bad)


def test_study_is_complete_and_reports(study):
    spec, res = study
    assert len(res.samples) == 6 and res.computed == 6
    assert all(len(s.rms_rad) == 3 for s in res.samples if not s.diverged)
    assert all(np.isfinite(s.final_rms_rad) for s in res.samples)
    rows = sorted((res.out / "samples").glob("part-*.parquet"))
    assert rows and not list((res.out / "samples").glob(".*.tmp"))
    state = json.loads((res.out / "study.json").read_text())
    assert state["status"] == "complete" and state["done"] == 6
    # the search started from the worst sample and evaluated its 2 d neighbours
    assert len(res.search) == 4
    doc = write_sweep_outputs(res)
    c = doc["convergence"]
    assert c["converged"] == sum(s.converged for s in res.samples)
    assert 0.0 <= c["ci95"][0] <= c["probability"] <= c["ci95"][1] <= 1.0
    assert doc["final_rms_rad"]["q50"] <= doc["final_rms_rad"]["q100"]
    worst = doc["worst_cases"][0]
    assert worst["final_rms_rad"] == max(s.score for s in res.samples + res.search)
    for f in ("sweep.json", "report.md", "report.html", "figures/rms_vs_parameters.png",
              "figures/divergence_map.png", "figures/worst_case.png"):
        assert (res.out / f).stat().st_size > 0, f
    assert doc["certificate"]["verdict"]  # observer B: the certificate says why it cannot
    md = (res.out / "report.md").read_text()
    # 6 samples: the rank-correlation column says it means little; a | in a cell is escaped
    assert "with the score over 6 samples; too few to mean much)" in md
    reason = doc["certificate"]["reason"]
    assert ("|" not in reason) or reason.replace("|", "\\|") in md
    assert 0.0 <= doc["engine"]["overhead_fraction"] < 1.0
    assert 0.0 <= doc["engine"]["scheduling_gap_fraction"] < 1.0
    assert doc["engine"]["search_wall_s"] > 0 and len(doc["engine"]["load_1min"]) == 2


def test_rollout_built_once_per_worker(study, client):
    from rcopt.sweep._evaluate import worker_cache_info

    spec, res = study
    info = client.run(worker_cache_info)
    builds = [v["builds"] for v in info.values()]
    key = next(iter(k for b in builds for k in b))
    # every worker that ran samples built the rollout once, however many samples it ran
    assert all(b.get(key, 0) <= 1 for b in builds) and sum(b.get(key, 0) for b in builds) >= 1


def test_rerun_is_deterministic_and_resumes(study, client, tmp_path):
    spec, full = study
    part = run_sweep(spec, tmp_path / "b", SweepSettings(
        samples=3, iterations=3, worst_starts=0, progress=False), client=client)
    assert [s.rms_rad for s in part.samples] == [s.rms_rad for s in full.samples[:3]]
    before = sorted(p.name for p in (tmp_path / "b" / "samples").glob("part-*"))
    more = run_sweep(spec, tmp_path / "b", SweepSettings(
        samples=6, iterations=3, worst_starts=0, progress=False), client=client)
    assert more.computed == 3  # only what was missing
    after = sorted(p.name for p in (tmp_path / "b" / "samples").glob("part-*"))
    assert set(before) < set(after)
    assert [s.rms_rad for s in more.samples] == [s.rms_rad for s in full.samples]
    assert [s.values for s in more.samples] == [s.values for s in full.samples]
    # the same folder with another study is refused
    from rcopt.errors import OutputExistsError

    with pytest.raises(OutputExistsError, match="another study"):
        run_sweep(spec, tmp_path / "b", SweepSettings(samples=6, iterations=4, progress=False),
                  client=client)


def test_divergence_is_recorded_with_its_trial(client, tmp_path, monkeypatch):
    """Stiffer learning (kd = 80): plants much lighter than the model diverge, at trial 6."""
    text = REFERENCE.read_text().replace(
        "segment_durations_s = [2.0, 2.0]", "segment_durations_s = [0.25, 0.25]").replace(
        "kd = 0.5", "kd = 80.0").replace("Delta_s = 0.010", "Delta_s = 0.001")
    path = tmp_path / "div.toml"
    path.write_text(text + "\n[uncertainty]\nmass_scale_min = [1.0, 0.3]\n"
                    "mass_scale_max = [1.0, 1.5]\n")
    spec = load_problem(path)
    res = run_sweep(spec, tmp_path / "d", SweepSettings(
        samples=6, iterations=6, worst_starts=1, search_rounds=1, progress=False),
        client=client)
    div = [r for r in res.samples if r.diverged]
    ok = [r for r in res.samples if not r.diverged]
    assert div and ok
    for r in div:
        assert 1 < r.diverged_at <= 6 and len(r.rms_rad) == r.diverged_at
        assert r.score == float("inf") and not r.converged
        assert r.values["mass_scale_2"] < max(o.values["mass_scale_2"] for o in ok)
    assert all(r.diverged_at == 0 and len(r.rms_rad) == 6 for r in ok)
    doc = write_sweep_outputs(res)
    assert doc["diverged"]["count"] == len(div)
    assert doc["convergence"]["converged"] == sum(r.converged for r in res.samples)
    assert doc["worst_cases"][0]["diverged"]
    assert doc["certificate"]["diverged_inside_certified_set"] == []  # observer B: not analysed
    # were the set certified, every diverged sample is flagged, in sweep.json and on the page
    import types

    import rcopt.plant_ilc

    def certified(spec, *, scope):
        return types.SimpleNamespace(analysed=True, certified=True, verdict="certified",
                                     reason="(test)", rho_range=None)

    monkeypatch.setattr(rcopt.plant_ilc, "plant_ilc_analysis", certified)
    doc = write_sweep_outputs(res)
    flagged = doc["certificate"]["diverged_inside_certified_set"]
    assert set(flagged) >= {r.id for r in div}
    assert all(r.diverged for r in res.samples + res.search if r.id in flagged)
    # the set varies only masses: a divergence inside it contradicts the certificate
    assert "inside the certified set" in doc["certificate"]["flag"]
    assert "**Flag:**" in (res.out / "report.md").read_text()
    assert "Flag:" in (res.out / "report.html").read_text()


def test_progress_shows_samples_rate_and_time_left(capsys, monkeypatch):
    from rcopt.sweep import _study

    clock = iter([100.0, 110.0, 111.0, 130.0])
    monkeypatch.setattr(_study.time, "perf_counter", lambda: next(clock))
    bar = _study._Progress(50, 10, True)  # 10 done before (a resumed study)
    bar.update(30)  # 20 computed in 10 s
    bar.update(31)  # 1 s later: off a terminal, a line every 5 s at most
    bar.update(50)
    lines = capsys.readouterr().err.splitlines()
    assert lines == ["sweep: 30/50 samples, 2/s, about 10 s left",
                     "sweep: 50/50 samples, 1.33/s, about 0 s left"]


def test_file_without_uncertainty_is_refused(tmp_path, capsys):
    from rcopt.cli import main

    plain = _small(tmp_path, extra="", name="plain.toml")
    t0 = time.perf_counter()
    code = main(["sweep", "--task", str(plain), "--samples", "4", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "no [uncertainty] section" in err[0]
    assert not (tmp_path / "o").exists() and time.perf_counter() - t0 < 5.0


def test_urdf_arm_is_refused_in_one_line(tmp_path, capsys):
    """The parametric plant is a planar arm's: a URDF arm with a set is refused before any work."""
    from rcopt.cli import main
    from rcopt.problem import problems_dir

    text = (problems_dir() / "ur5_painting.toml").read_text().replace(
        '"robots/', f'"{problems_dir()}/robots/')
    path = tmp_path / "ur5_set.toml"
    path.write_text(text + "\n[uncertainty]\nmass_scale_min = 0.9\nmass_scale_max = 1.1\n")
    t0 = time.perf_counter()
    code = main(["sweep", "--task", str(path), "--samples", "2", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "rcopt sweep samples planar arms" in err[0], err
    assert not (tmp_path / "o").exists() and time.perf_counter() - t0 < 5.0


def test_search_flags_reach_the_settings_and_bad_ones_name_the_flag(tmp_path, capsys,
                                                                    monkeypatch):
    import rcopt.sweep
    from rcopt.cli import main

    path = _small(tmp_path)
    code = main(["sweep", "--task", str(path), "--samples", "4", "--search-rounds", "-2",
                 "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err == ["rcopt sweep: error: --search-rounds = -2; expected a whole "
                                 "number >= 0."], err
    assert not (tmp_path / "o").exists()
    seen = {}

    def fake_run(spec, out, settings, *, force=False):
        seen["settings"] = settings
        raise KeyboardInterrupt  # stop before any work

    monkeypatch.setattr(rcopt.sweep, "run_sweep", fake_run)
    code = main(["sweep", "--task", str(path), "--samples", "4", "--search-starts", "0",
                 "--search-rounds", "5", "--out", str(tmp_path / "o")])
    assert code == 130
    assert (seen["settings"].worst_starts, seen["settings"].search_rounds) == (0, 5)


def test_bad_range_names_the_key(tmp_path):
    from rcopt.errors import ProblemFileError

    bad = _small(tmp_path, extra="\n[uncertainty]\npitch_amplitude_min_rad = 0.1\n")
    with pytest.raises(ProblemFileError, match="pitch_amplitude_max_rad too"):
        load_problem(bad)
    bad = _small(tmp_path, extra="\n[uncertainty]\nfriction_scale_min = 2.0\n")
    with pytest.raises(ProblemFileError, match=r"friction_scale_max"):
        load_problem(bad)


def test_shipped_painting_sweep_has_a_set():
    from rcopt.problem import problems_dir

    spec = load_problem(problems_dir() / "painting_sweep.toml")
    dims, _ = dimensions(spec)
    assert len(dims) >= 15


@pytest.mark.slow
def test_killed_worker_study_completes(tmp_path):
    """One of two workers is killed mid-study; its tasks are retried and every sample lands."""
    from dask.distributed import Client, LocalCluster

    spec = load_problem(_small(tmp_path))
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=50)
    client = Client(cluster)
    killed = []

    def killer():
        parts = tmp_path / "k" / "samples"
        while not (parts.exists() and any(parts.glob("part-*.parquet"))):
            time.sleep(0.05)
        pids = client.run(os.getpid)
        pid = sorted(pids.values())[0]
        os.kill(pid, signal.SIGKILL)
        killed.append(pid)

    t = threading.Thread(target=killer, daemon=True)
    t.start()
    try:
        res = run_sweep(spec, tmp_path / "k", SweepSettings(
            samples=12, iterations=3, batch_size=1, worst_starts=0, progress=False),
            client=client)
    finally:
        client.close()
        cluster.close()
    assert killed and [s.id for s in res.samples] == list(range(12))
    assert json.loads((res.out / "study.json").read_text())["status"] == "complete"


def test_worst_case_search_shows_progress(tmp_path, capsys):
    """The search's evaluations report progress as the samples do (they can be most of a run)."""
    import types

    from rcopt.sweep import _study
    from rcopt.sweep._space import dimensions, require_set, unit_samples

    spec = load_problem(_small(tmp_path))
    dims, fixed = dimensions(spec)
    unit = unit_samples(len(dims), 3, 3)

    class Runner:
        task = types.SimpleNamespace(iterations=2)
        n_workers = 2

        def run(self, kind, items, batch, extra, on_done):
            rows = [{"id": k, **v, **extra(k), "rms_rad": [0.2, 0.1], "diverged_at": 0}
                    for k, v in items]
            on_done(len(rows))
            return rows

    folder = types.SimpleNamespace(rows=lambda kind: [])
    samples = [_study._to_result({"id": k, **dict(zip([d.name for d in dims], u, strict=True)),
                                  "rms_rad": [0.2, 0.1 * (k + 1)], "diverged_at": 0},
                                 [d.name for d in dims], 2) for k, u in enumerate(unit)]
    settings = SweepSettings(samples=3, iterations=2, worst_starts=1, search_rounds=2,
                             progress=True)
    rows = _study._search(samples, dims, fixed, unit, folder, Runner(), settings, require_set(spec))
    err = capsys.readouterr().err.splitlines()
    total = 2 * 2 * len(dims)
    assert rows and err and all(f"/{total} search evaluations (at most)" in x for x in err)
    assert err[0].startswith(f"sweep: {2 * len(dims)}/{total} ")
    # quiet when progress is off
    _study._search(samples, dims, fixed, unit, folder, Runner(),
                   SweepSettings(samples=3, iterations=2, worst_starts=1, search_rounds=2,
                                 progress=False), require_set(spec))
    assert capsys.readouterr().err == ""


def _sigint_blocked() -> bool:
    return signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, [])


@pytest.mark.parametrize("ctrl_c", [False, True], ids=["quiet", "Ctrl-C during the start"])
def test_local_cluster_starts_with_ctrl_c_held_and_a_worker_preload(monkeypatch, ctrl_c):
    """The workers start with SIGINT blocked (inherited across their exec; the preload makes
    them ignore it, restarts too); a Ctrl-C during the cluster's start is held, not ignored,
    and given to the study's handler once the start is done (before: SIG_IGN, and that
    Ctrl-C was lost), and the cluster and client are closed."""
    import dask.distributed

    from rcopt.sweep import _study
    from rcopt.sweep._worker_setup import dask_setup

    seen: dict = {"events": []}

    class Cluster:
        def __init__(self, **kw):
            seen["blocked"], seen["kw"] = _sigint_blocked(), kw
            seen["during"] = signal.getsignal(signal.SIGINT)
            if ctrl_c:
                os.kill(os.getpid(), signal.SIGINT)  # as Ctrl-C does, half-way through
            seen["events"].append("started")

        def close(self):
            seen["events"].append("cluster closed")

    class Client:
        def __init__(self, cluster):
            seen["events"].append("client")

        def close(self):
            seen["events"].append("client closed")

    monkeypatch.setattr(dask.distributed, "LocalCluster", Cluster)
    monkeypatch.setattr(dask.distributed, "Client", Client)

    def handler(signum, frame):
        seen["events"].append("SIGINT")
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, handler)
    try:
        settings = SweepSettings(samples=1, workers=3, progress=False)
        if ctrl_c:
            with pytest.raises(KeyboardInterrupt):
                _study._client(settings)
            assert seen["events"] == ["started", "client", "SIGINT", "client closed",
                                      "cluster closed"]
        else:
            client, cluster, n = _study._client(settings)
            assert n == 3 and seen["events"] == ["started", "client"]
        assert seen["blocked"] and seen["during"] not in (signal.SIG_IGN, signal.SIG_DFL)
        assert not _sigint_blocked() and signal.getsignal(signal.SIGINT) is handler
        assert seen["kw"]["n_workers"] == 3
        assert seen["kw"]["preload"] == ["rcopt.sweep._worker_setup"]
        # the scheduler's HTTP server on a free port, not 8787 (a second cluster warned)
        assert seen["kw"]["scheduler_kwargs"] == {"dashboard": False,
                                                  "dashboard_address": "127.0.0.1:0"}
        dask_setup(None)  # what a (restarted) worker runs at its start
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)


@pytest.mark.slow
def test_local_workers_ignore_ctrl_c_and_the_study_keeps_its_handler():
    """Ctrl-C reaches a LocalCluster's workers too: they ignore it (from their start, and a
    restarted one as well), the study's own handler is back once the cluster is up."""
    from rcopt.sweep import _study

    def handler(signum, frame):  # pragma: no cover - not called
        raise KeyboardInterrupt

    def disposition():
        import signal as s

        return s.getsignal(s.SIGINT) == s.SIG_IGN

    previous = signal.signal(signal.SIGINT, handler)
    try:
        client, cluster, n = _study._client(SweepSettings(samples=1, workers=1, progress=False))
        try:
            assert signal.getsignal(signal.SIGINT) is handler and n == 1
            assert list(client.run(disposition).values()) == [True]
            client.restart()  # a new worker process, started after the handler was restored
            assert list(client.run(disposition).values()) == [True]
        finally:
            client.close()
            cluster.close()
    finally:
        signal.signal(signal.SIGINT, previous)


@pytest.mark.slow
def test_ctrl_c_leaves_a_consistent_folder(tmp_path):
    """SIGINT to `rcopt sweep` mid-study: no half part, state 'interrupted', a rerun finishes."""
    task = _small(tmp_path)
    out = tmp_path / "c"
    cmd = [sys.executable, "-m", "rcopt", "sweep", "--task", str(task), "--samples", "12",
           "--iterations", "3", "--workers", "2", "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    while not (out / "samples").exists() or not any((out / "samples").glob("part-*.parquet")):
        time.sleep(0.05)
        assert proc.poll() is None
    os.killpg(proc.pid, signal.SIGINT)  # as Ctrl-C does: the workers get it too
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130
    # one line, no worker tracebacks (progress lines aside)
    assert [x for x in err.splitlines() if not x.startswith("sweep: ")] == [
        "rcopt sweep: interrupted (SIGINT)"], err
    state = json.loads((out / "study.json").read_text())
    assert state["status"] == "interrupted"
    import pyarrow.parquet as pq

    parts = (out / "samples").glob("part-*.parquet")
    done = [r for p in parts for r in pq.read_table(p).to_pylist()]
    assert 0 < len(done) < 12 and all(len(r["rms_rad"]) == 3 for r in done)
    rerun = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert rerun.returncode in (0, 1), rerun.stderr
    assert json.loads((out / "study.json").read_text())["status"] == "complete"
    cert = json.loads((out / "sweep.json").read_text())["certificate"]
    assert (f"certificate for the set's masses, inertias and payload: {cert['verdict']}"
            in rerun.stdout), rerun.stdout


@pytest.mark.slow
def test_one_ctrl_c_during_the_cluster_start_stops_the_study(tmp_path):
    """SIGINT to `rcopt sweep` while its LocalCluster starts (study.json says 'running', no
    sample yet): exit 130 with the one line, state 'interrupted', no worker tracebacks; before,
    the start ignored it and the study ran to the end (exit 0)."""
    task = _small(tmp_path)
    out = tmp_path / "s"
    cmd = [sys.executable, "-m", "rcopt", "sweep", "--task", str(task), "--samples", "12",
           "--iterations", "3", "--workers", "2", "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)

    def running() -> bool:
        try:
            return json.loads((out / "study.json").read_text())["status"] == "running"
        except (OSError, ValueError, KeyError):
            return False

    while not running():
        time.sleep(0.01)
        assert proc.poll() is None
    time.sleep(0.5)  # inside the cluster's start (seconds)
    assert not list(out.glob("samples/part-*.parquet"))
    os.killpg(proc.pid, signal.SIGINT)  # as Ctrl-C does: the starting workers get it too
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    lines = err.splitlines()  # the start line, then the one line of the interrupt
    assert lines[0].startswith("sweep: 12 of 12 samples to run (0 already in "), err
    assert lines[1:] == ["rcopt sweep: interrupted (SIGINT)"], err
    assert json.loads((out / "study.json").read_text())["status"] == "interrupted"


def test_report_numbers_and_ranges_to_four_digits():
    """The certificate's rho range is printed as [0.7692, 1.3], not unrounded (new-user trial)."""
    from rcopt.sweep._report import _g

    assert _g([0.7692307692307693, 1.3000000000000003]) == "[0.7692, 1.3]"
    assert _g(None) == "-" and _g(12) == "12" and _g(0.123456) == "0.1235"


def test_resume_with_nothing_left_starts_no_cluster(study, tmp_path, monkeypatch, capsys):
    """A rerun on a finished study (every sample and search point in the folder) writes the
    outputs from what is stored and starts no cluster (before: a LocalCluster, tens of
    seconds, for nothing)."""
    import dataclasses
    import shutil

    from rcopt.cli import main
    from rcopt.sweep import _study

    spec, res = study
    out = tmp_path / "done"
    shutil.copytree(res.out, out)
    write_sweep_outputs(dataclasses.replace(res, out=out))  # the first run's outputs
    written = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()
               and p.name != "study.json"}

    def no_cluster(settings):
        raise AssertionError("a cluster was started for a study with nothing left to compute")

    monkeypatch.setattr(_study, "_client", no_cluster)
    code = main(["sweep", "--task", str(spec.source), "--samples", "6", "--iterations", "3",
                 "--search-rounds", "1", "--out", str(out)])
    captured = capsys.readouterr()
    assert code in (0, 1), captured.err
    assert "; 0 computed now; " in captured.out
    assert (f"sweep: all 6 samples and the worst-case search's 4 points already in {out}; "
            "nothing to compute, no cluster started") in captured.err.splitlines()
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["worst_cases"][0]["final_rms_rad"] == max(
        s.score for s in res.samples + res.search)
    assert json.loads((out / "study.json").read_text())["status"] == "complete"
    # nothing new: sweep.json, the report and its figures are left as the first run wrote them
    # (the figures are not drawn again; the engine stays that of the run that computed)
    assert {p: p.stat().st_mtime_ns for p in written} == written
    assert doc["engine"]["samples_per_s"] == res.engine["samples_per_s"]


def _closed_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # closed again when the block ends: nothing listens


def test_scheduler_where_nothing_listens_fails_at_once(tmp_path, capsys):
    """--scheduler at a closed port: one line naming the address, exit 2, in seconds (before:
    Dask's 30 s connect timeout), and no study folder left behind."""
    from rcopt.cli import main

    address = f"tcp://127.0.0.1:{_closed_port()}"
    t0 = time.perf_counter()
    code = main(["sweep", "--task", str(_small(tmp_path)), "--samples", "2", "--scheduler",
                 address, "--out", str(tmp_path / "o")])
    elapsed = time.perf_counter() - t0
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(f"rcopt sweep: error: --scheduler {address}: nothing listens at "
                             f"127.0.0.1:{address.rsplit(':', 1)[1]} ("), err
    assert "expected the address of a running Dask scheduler" in err[0]
    assert elapsed < 10.0 and not (tmp_path / "o").exists()


def test_scheduler_probe_accepts_a_listener_and_names_a_missing_port():
    import socket

    from rcopt.errors import InputError
    from rcopt.sweep._study import _probe_scheduler

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        _probe_scheduler(f"tcp://127.0.0.1:{s.getsockname()[1]}")  # no error
        _probe_scheduler(f"127.0.0.1:{s.getsockname()[1]}")
    with pytest.raises(InputError, match=r"^--scheduler tcp://localhost: missing port number"):
        _probe_scheduler("tcp://localhost")
    _probe_scheduler("inproc://10.0.0.1/1/2")  # not TCP: left to Dask


def test_resume_with_only_search_points_left_starts_the_cluster_for_them(study, client, tmp_path,
                                                                        capsys, monkeypatch):
    """Every sample in the folder, the search's points not: the cluster starts (once) when the
    search needs it, and its start line says what for."""
    import shutil

    from dask.distributed import Client

    from rcopt.sweep import _study

    spec, res = study
    out = tmp_path / "search-left"
    shutil.copytree(res.out, out)
    shutil.rmtree(out / "search")
    starts = []

    def connect(settings):  # a client of the module's cluster (the study closes it)
        starts.append(settings)
        return Client(client.scheduler.address), None, 2

    monkeypatch.setattr(_study, "_client", connect)
    again = run_sweep(spec, out, SweepSettings(samples=6, iterations=3, worst_starts=1,
                                               search_rounds=1, progress=True))
    err = capsys.readouterr().err.splitlines()
    assert len(starts) == 1 and again.computed == 0 and again.search_computed == 4
    assert err[0] == (f"sweep: all 6 samples in {out}; the worst-case search has points to "
                      "run; starting a local Dask cluster ..."), err
    assert [s.rms_rad for s in again.search] == [s.rms_rad for s in res.search]
