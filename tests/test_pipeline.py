"""Tests of rcopt.pipeline: the stages of design() in order, per-method results, verdicts
(the converged ratio of the problem file, the limits, the wording), option checks, divergence as
a result, and the codegen stage (the best method's reference and last-trial learning input
compiled in, built and checked; recorded as not done without a compiler)."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
from helpers import PAINTING, SMALL
from helpers import painting_variant as variant

from rcopt import pipeline
from rcopt._native import find_compiler
from rcopt.errors import InputError, ProblemFileError
from rcopt.pipeline import (
    STAGES,
    DesignResult,
    StageEvent,
    design,
)
from rcopt.problem import load_problem
from rcopt.trajectory import LIMIT_RATIO_TOL

#: The learning of SMALL falls to about 0.23 of the first trial's RMS error in 3 trials.
RATIO = {"iterations = 80\n": "iterations = 80\nconverged_ratio = 0.3\n"}


def with_rms(m, rms):
    """The method result ``m`` with its RMS errors per trial replaced."""
    sim = dataclasses.replace(m.simulation, rms_rad=np.asarray(rms, dtype=float))
    return dataclasses.replace(m, simulation=sim)


def with_limit_ratio(m, ratio):
    """The method result ``m`` with its reference's dense limit ratio replaced."""
    obj = dataclasses.replace(m.reference.objective, max_limit_ratio=ratio)
    return dataclasses.replace(m, reference=dataclasses.replace(m.reference, objective=obj))


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> tuple[DesignResult, list[StageEvent]]:
    spec = load_problem(variant(tmp_path_factory.mktemp("pipe"), {**SMALL, **RATIO}))
    events: list[StageEvent] = []
    res = design(
        spec, methods=["cubic", "rational"], placement="nonuniform", iterations=3, codegen=False,
        progress=events.append,
    )
    return res, events


def test_stages_run_in_order_and_report_progress(run):
    res, events = run
    # every stage starts before it ends; per method: reference, metrics, simulation
    order = [(e.stage, e.method, e.state) for e in events]
    assert order[0] == ("model", None, "start")
    for method in ("cubic", "rational"):
        mine = [s for s, m, st in order if m == method and st == "done"]
        assert mine == ["reference", "metrics", "simulation"]
    assert order[-1] == ("codegen", None, "skipped")
    assert {e.stage for e in events} == set(STAGES)
    for e in events:
        if e.state == "done":
            assert e.elapsed_s is not None and e.elapsed_s >= 0
            assert e.line().startswith(f"[{e.stage}") and " done in " in e.line()
    assert res.codegen is None


def test_method_results(run):
    res, _ = run
    assert list(res.methods) == ["cubic", "rational"]
    cubic, rational = res.methods["cubic"], res.methods["rational"]
    # cubic went through IPOPT, rational was interpolated (solve=False, documented)
    assert cubic.reference.solver is not None and cubic.reference.solver.success
    assert rational.reference.solver is None
    for m in res.methods.values():
        assert m.simulation.n_trials == 3 and m.diverged_at is None
        assert m.metrics is not None and m.rms_jerk == pytest.approx(np.max(m.metrics.rms_jerk))
        # the learning works from the first trials on: strictly falling RMS error
        assert m.rms_falling and m.ratio < 0.5
        assert set(m.timings_s) == {"reference", "metrics", "simulation"}
        assert m.reference.placement == "nonuniform"
    assert res.iterations == 3 and res.placement == "nonuniform"
    assert res.timings_s["total"] >= sum(res.timings_s[s] for s in STAGES) - 1e-9
    assert res.stability.certified and res.certified


def test_converged_ratio_is_the_problem_files(run):
    res, _ = run
    # [ilc].converged_ratio = 0.3 of the fixture's file decides "converged" (0.1 would not)
    assert res.converged_ratio == 0.3
    for m in res.methods.values():
        assert m.converged_ratio == 0.3 and 0.1 < m.ratio <= 0.3 and m.verdict == "converged"
    assert res.converged and res.success
    assert load_problem(PAINTING).ilc.converged_ratio == 0.1  # the default


@pytest.mark.parametrize("value", ["1.0", "0.0", "-0.1", "true"])
def test_converged_ratio_must_be_a_fraction(tmp_path, value):
    path = variant(tmp_path, {"iterations = 80\n": f"iterations = 80\nconverged_ratio = {value}\n"})
    with pytest.raises(ProblemFileError, match=r"\[ilc\]\.converged_ratio = "):
        load_problem(path)


def test_verdicts_and_best_method(run):
    res, _ = run
    cubic = dataclasses.replace(res.methods["cubic"], converged_ratio=0.1)

    assert with_rms(cubic, [1.0, 0.5, 0.1]).verdict == "converged"
    assert with_rms(cubic, [1.0, 0.5, 0.2]).verdict == "improving"
    assert dataclasses.replace(with_rms(cubic, [1.0, 0.5, 0.2]), converged_ratio=0.2).verdict \
        == "converged"
    assert with_rms(cubic, [1.0, 1.5, 1.2]).verdict == "not converging"
    assert not with_rms(cubic, [1.0, 1.5, 0.2]).rms_falling
    assert dataclasses.replace(cubic, diverged_at=2).verdict == "diverged"
    # best: lowest last RMS among methods that did not diverge
    methods = {
        "cubic": with_rms(cubic, [1.0, 0.01]),
        "rational": with_rms(res.methods["rational"], [1.0, 0.02]),
    }
    r2 = dataclasses.replace(res, methods=methods)
    assert r2.best_method == "cubic" and r2.converged and r2.success
    methods["cubic"] = dataclasses.replace(methods["cubic"], diverged_at=2)
    r3 = dataclasses.replace(res, methods=methods)
    assert r3.best_method == "rational" and not r3.converged and not r3.success


def test_a_method_over_the_limits_is_flagged_and_not_chosen(run):
    res, _ = run
    cubic, rational = res.methods["cubic"], res.methods["rational"]
    assert cubic.max_limit_ratio is not None and cubic.max_limit_ratio < 1 and cubic.limits_met
    assert rational.max_limit_ratio is None and rational.limits_met  # interpolated: unchecked
    # cubic has the lower last RMS error but exceeds the limits by 8 % between sample points
    over = with_limit_ratio(with_rms(cubic, [1.0, 0.01]), 1.08)
    assert not over.limits_met
    assert with_limit_ratio(cubic, 1.0 + 0.5 * LIMIT_RATIO_TOL).limits_met
    r = dataclasses.replace(res, methods={"cubic": over,
                                          "rational": with_rms(rational, [1.0, 0.02])})
    assert r.best_method == "rational" and r.methods_exceeding_limits == ["cubic"]
    assert r.success  # the method chosen meets the limits
    lines = dict((text.split(":")[0], (ok, text)) for ok, text in r.verdict_lines())
    ok, text = lines["Limits"]
    assert not ok and "cubic by 8 % exceeds [design.limits] between sample points" in text
    assert "not chosen as the best method" in text
    assert lines["Best method"][0] and "Best method: rational" in lines["Best method"][1]
    summary = r.summary()
    assert f"ATTENTION: {text}" in summary.splitlines()
    # when no method meets them, the lowest error is chosen anyway, and it is not a success
    both = dataclasses.replace(r, methods={"cubic": over, "rational": with_limit_ratio(
        with_rms(cubic, [1.0, 0.02]), 1.03)})
    assert both.best_method == "cubic" and not both.success
    lines = dict((text.split(":")[0], (ok, text)) for ok, text in both.verdict_lines())
    assert "no method meets them" in lines["Limits"][1]
    assert not lines["Best method"][0] and "it exceeds [design.limits]" in lines["Best method"][1]


def test_design_picks_a_method_within_the_limits(tmp_path, monkeypatch):
    # the design itself: a reference whose dense check exceeds the limits is not the best
    # method, even when its error is the lowest (here: the quintic, pushed 8 % over)
    real = pipeline.design_reference

    def over_for_quintic(spec, method, **kw):
        ref = real(spec, method, **kw)
        if method != "quintic":
            return ref
        obj = dataclasses.replace(ref.objective, max_limit_ratio=1.08)
        return dataclasses.replace(ref, objective=obj)

    monkeypatch.setattr(pipeline, "design_reference", over_for_quintic)
    res = design(load_problem(variant(tmp_path, {**SMALL, **RATIO})),
                 methods=["cubic", "quintic"], iterations=3, codegen=False)
    cubic, quintic = res.methods["cubic"], res.methods["quintic"]
    assert quintic.rms_last_rad < cubic.rms_last_rad  # it would be the best otherwise
    assert quintic.max_limit_ratio == 1.08 and not quintic.limits_met
    assert res.methods_exceeding_limits == ["quintic"] and res.best_method == "cubic"
    assert res.success  # converged, certified, and the method chosen meets the limits


def test_summary_table(run):
    res, _ = run
    lines = res.summary().splitlines()
    assert lines[0] == (f"{res.task}: learning converged (3 trials), stability "
                        f"{res.stability.verdict_line()}, best method {res.best_method}")
    assert res.stability.verdict_line().startswith("CERTIFIED for the plant of the file")
    assert lines[1].split()[:3] == ["method", "first", "RMS"]
    assert len(lines) == 5  # a success has no ATTENTION lines
    body = {line.split()[0]: line.split() for line in lines[3:]}
    assert set(body) == {"cubic", "rational"}
    cubic = res.methods["cubic"]
    assert float(body["cubic"][1]) == pytest.approx(cubic.rms_first_rad, rel=1e-3)
    assert float(body["cubic"][2]) == pytest.approx(cubic.rms_last_rad, rel=1e-3)
    assert float(body["cubic"][5]) == pytest.approx(cubic.max_limit_ratio, rel=1e-2)
    assert body["rational"][5] == "-"  # not checked
    assert body["cubic"][-1] == cubic.verdict
    # the rows are the numbers of summary_rows(), the one source of terminal and report
    rows = {r["method"]: r for r in res.summary_rows()}
    assert rows["cubic"]["rms_last_rad"] == cubic.rms_last_rad
    assert rows["cubic"]["ipopt_iterations"] == cubic.reference.solver.iterations
    assert rows["rational"]["path_error"] is None and rows["rational"]["ipopt_status"] is None


def test_not_converged_is_not_a_success_and_says_so(run):
    # what `rcopt design --iterations 2` gives: the error fell, but not to the converged ratio
    res, _ = run
    slow = {k: with_rms(m, [1.0, 0.7, 0.5]) for k, m in res.methods.items()}
    r = dataclasses.replace(res, methods=slow)
    assert not r.converged and not r.success
    head = r.summary().splitlines()[0]
    assert head.startswith(f"{res.task}: learning NOT converged (3 trials), stability CERTIFIED")
    ok, text = r.verdict_lines()[0]
    assert not ok and text == (
        "Learning: 0 of 2 methods converged over 3 trials; the RMS error falls by a factor of "
        "2 or more; cubic and rational improving, but above [ilc].converged_ratio = 0.3 "
        "(last / first RMS error 0.5, 0.5)."
    )
    assert f"ATTENTION: {text}" in r.summary().splitlines()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"methods": ["cubic", "spline"]}, "method = 'spline'"),
        ({"methods": []}, "non-empty list"),
        ({"methods": "cubic"}, "non-empty list"),
        ({"methods": ["rational"], "placement": "optimized"}, "rational.*optimized"),
        ({"placement": "dense"}, "placement = 'dense'"),
        ({"iterations": 0}, "iterations = 0"),
    ],
)
def test_bad_options_fail_before_any_work(kwargs, match):
    events: list[StageEvent] = []
    with pytest.raises(InputError, match=match):
        design(load_problem(PAINTING), codegen=False, progress=events.append, **kwargs)
    assert events == []


def test_divergence_is_a_result_not_an_error(tmp_path):
    # learning gains far too large (h1 = kd h + kp h^2 / 2 = 3.05 > 2): the iteration blows up
    path = variant(tmp_path, {
        **SMALL,
        "kp = [100.0, 100.0]     # 1/s^2": "kp = [100000.0, 100000.0]",
        "kd = [20.0, 20.0]       # 1/s\nDelta_s": "kd = [3000.0, 3000.0]\nDelta_s",
        "iterations = 80": "iterations = 80\ndivergence_factor = 2.0",
    })
    res = design(load_problem(path), methods=["rational"], iterations=10, codegen=False)
    m = res.methods["rational"]
    assert m.diverged_at is not None and 1 < m.diverged_at < 10
    assert m.simulation.n_trials == m.diverged_at and m.verdict == "diverged"
    assert "diverged at trial" in (m.divergence_message or "")
    assert res.best_method is None and not res.converged and not res.success
    # the lifted ILC analysis agrees: rho = |1 - h1| > 1
    assert not res.certified and res.stability.ilc.verdict == "not convergent"
    # the wording: where it stopped (not "(10 trials)"), and each reason said once
    k = m.diverged_at
    head = res.summary().splitlines()[0]
    assert f"(10 trials asked; rational stopped at trial {k})" in head
    assert "(10 trials)" not in res.summary()
    learning, stability, best = res.verdict_lines()
    assert learning == (False, "Learning: 0 of 1 methods converged (10 trials asked); rational "
                               f"diverged at trial {k}.")
    assert not stability[0] and stability[1].startswith(
        f"Stability: NOT CERTIFIED for {res.stability.scope}")  # the scope (issue 13)
    assert ": nominal ILC not convergent; learning law for the plant of the file: " in stability[1]
    assert stability[1].count("not convergent") == 1 and stability[1].count("ILC") == 1
    # the parts that do hold are named as such (the LMIs do not depend on the learning gains)
    assert res.stability.decay.certified
    assert "; certified for the nominal model: decay alpha = " in stability[1]
    assert best == (False, "Best method: none (every method diverged).")


def _table(files, name):
    """A const table of the package's rcopt_controller_data.c as a flat array."""
    text = files["rcopt_controller_data.c"].decode()
    body = re.search(rf"{name}\[\d+\] = \{{(.*?)\}};", text, re.S).group(1)
    return np.array([float(x) for x in body.replace("\n", " ").split(",")])


@pytest.fixture(scope="module")
def with_codegen(tmp_path_factory) -> DesignResult:
    spec = load_problem(variant(tmp_path_factory.mktemp("cg"), SMALL))
    return design(spec, methods=["cubic", "rational"], placement="nonuniform", iterations=2)


def test_codegen_stage_keeps_the_package_in_memory(with_codegen):
    """The package compiles in the best method's reference and its last trial's u_l, taken from
    its trials (nothing is simulated again), and is built and checked like `rcopt codegen`."""
    res = with_codegen
    cg = res.codegen
    best = res.methods[res.best_method]
    assert cg is not None and cg.method == res.best_method
    assert all(isinstance(v, bytes) and v for v in cg.files.values())
    sim = best.simulation
    np.testing.assert_array_equal(_table(cg.files, "rcopt_q_r_table"), sim.last.q_r.ravel())
    np.testing.assert_array_equal(_table(cg.files, "rcopt_dq_r_table"), sim.last.dq_r.ravel())
    np.testing.assert_array_equal(_table(cg.files, "rcopt_u_l_table"), sim.last.u_l.ravel())
    other = next(m for m in res.methods.values() if m.method != res.best_method)
    assert not np.array_equal(other.simulation.last.u_l, sim.last.u_l)  # the tables can tell
    if find_compiler() is None:
        assert cg.status == "not compiled", cg
    else:
        assert cg.status == "checked", cg
        assert "compiled and run" in cg.message


def test_codegen_stage_without_a_compiler_is_not_done(with_codegen, monkeypatch, tmp_path):
    """Without a C compiler the package is generated but the stage says it was not compiled,
    in the outcome, metrics.json and the report (docs/report.md)."""
    import json

    from rcopt import _native
    from rcopt.report import write_report

    res = with_codegen
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(_native, "find_compiler", lambda: None)
    outcome = pipeline._run_codegen(res.spec, res.methods[res.best_method], None)
    assert outcome.status == "not compiled" and outcome.message.startswith("no C compiler")
    assert outcome.files.keys() == res.codegen.files.keys()
    folder = write_report(dataclasses.replace(res, codegen=outcome), tmp_path / "report")
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["codegen"]["status"] == "not compiled"
    assert metrics["codegen"]["method"] == metrics["verdict"]["best_method"] == res.best_method
    assert "C code: not compiled: no C compiler" in (folder / "report.md").read_text()


def test_doctests():
    import doctest

    from rcopt import pipeline, report

    for module in (pipeline, report):
        out = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert out.failed == 0 and out.attempted > 0, module.__name__


# --------------------------------------------------------------------------------------------
# The stability stage in a background process: the same results as in one process
# --------------------------------------------------------------------------------------------


def _same(a, b, where="certificate"):
    """a equals b, floats to 1e-12 relative, wall times (keys with time, elapsed, wall) and the
    SDP solution cache's counts (keys with cached: the second run finds the first's) aside."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            if not re.search(r"time|timing|elapsed|wall|cached", str(k)):
                _same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{k}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert a == b or (np.isnan(a) and np.isnan(b)) or abs(a - b) <= 1e-12 * abs(a), where
    else:
        assert a == b, where


@pytest.mark.parametrize("scope, torque_limit", [
    ("nominal", False),  # the certificate reads no reference: it starts before the first
    ("plant", False),  # the plant's gain LMI reads the best reference's peaks: after the trials
    pytest.param("plant", True, marks=pytest.mark.slow),
])
def test_stability_in_a_worker_gives_the_same_design(tmp_path, scope, torque_limit):
    from rcopt._background import Worker
    from rcopt.certificate import certificate_dict

    changes = dict(SMALL)
    if torque_limit:  # the certificate reads the best method's reference torque
        changes["[controller]\n"] = "[controller]\ntorque_limit = [400.0, 300.0]\n"
    spec = load_problem(variant(tmp_path, changes))
    kwargs = dict(methods=["rational"], iterations=2, codegen=False, scope=scope)
    alone = design(spec, **kwargs)
    events: list[StageEvent] = []
    so_far: list[DesignResult] = []
    with Worker(preload=("rcopt.certificate",)) as worker:
        beside = design(spec, worker=worker, progress=events.append,
                        while_certifying=so_far.append, **kwargs)
    assert alone.background_stages == () and beside.background_stages == ("stability",)
    # called once, before the certificate was back, with everything else
    assert len(so_far) == 1 and so_far[0].stability is None
    assert so_far[0].methods == beside.methods and so_far[0].best_method == beside.best_method
    for a, b in zip(alone.methods.values(), beside.methods.values(), strict=True):
        np.testing.assert_array_equal(a.reference.joint_points, b.reference.joint_points)
        np.testing.assert_array_equal(a.simulation.rms_rad, b.simulation.rms_rad)
        np.testing.assert_array_equal(a.simulation.last.u_l, b.simulation.last.u_l)
    _same(certificate_dict(alone.stability), certificate_dict(beside.stability))
    assert beside.stability.certified == alone.stability.certified
    assert bool(beside.stability.saturation) == torque_limit
    # the stage lines say where and when the stage ran
    order = [(e.stage, e.state) for e in events]
    start = order.index(("stability", "start"))
    early = scope == "nominal" and not torque_limit
    assert (start < order.index(("reference", "start"))) == early
    done = next(e for e in events if e.stage == "stability" and e.state == "done")
    assert "in a background process beside" in done.message
    # it names what ran meanwhile, and no codegen stage where there is none (codegen=False)
    assert "codegen" not in done.message
    assert ("beside the references, simulations" in done.message) == early
    assert done.elapsed_s == beside.timings_s["stability"] > 0


def test_trials_in_cover_only_for_the_cover_the_proof_is_over(run):
    """pipeline._trials_in_cover attaches the best method's check only where the certificate's
    plant condition is proven over the same cover; otherwise (no proven cover, another cover,
    the PD law) the certificate is returned as it is."""
    from rcopt.learning.plant_symbol import reference_cover
    from rcopt.pipeline import _trials_in_cover
    from rcopt.simulation import CoverCheck

    res, _ = run
    m = res.methods["cubic"]
    assert _trials_in_cover(res.stability, m) is res.stability  # PD law: no law part
    q = np.stack([np.zeros(3), np.linspace(-1.0, -0.8, 3)], axis=1)
    cover = reference_cover(q, np.zeros((3, 2)), 0.1, margin_rad=0.1)
    check = CoverCheck(cover=cover, trials=3, first_left=None, left_t_s=None,
                       left_theta2_rad=None, left_error_rad=None, n_left=0,
                       largest_error_rad=1e-3)
    m = dataclasses.replace(m, simulation=dataclasses.replace(m.simulation, cover_check=check))
    law = {"name": "gradient", "conditions": [], "checked": [], "not_checked": [],
           "cover": None}
    stab = dataclasses.replace(res.stability, law=law)
    assert _trials_in_cover(stab, m) is stab  # proven over every configuration (or unproven)
    other = {"theta2_min_rad": cover.theta2_min_rad - 0.01,
             "theta2_max_rad": cover.theta2_max_rad}
    stab = dataclasses.replace(res.stability, law={**law, "cover": other})
    assert _trials_in_cover(stab, m) is stab  # another trial's cover
    same = {"theta2_min_rad": cover.theta2_min_rad, "theta2_max_rad": cover.theta2_max_rad}
    got = _trials_in_cover(dataclasses.replace(res.stability, law={**law, "cover": same}), m)
    assert got.law["trials_in_cover"]["covered_trials"] == 3
    assert got.certified == res.stability.certified  # the verdict is not changed


@pytest.mark.slow
def test_a_gradient_design_checks_its_trials_against_the_proven_cover(tmp_path):
    """End to end (about 20 s): rcopt design with [ilc].law = "gradient" proves the plant
    condition over the trial's cover, checks every simulated trial against it and says so in
    the stage line, the certificate and metrics.json."""
    from rcopt.report import metrics_dict

    spec = load_problem(variant(tmp_path, {
        **SMALL, "iterations = 80\n": 'iterations = 80\nlaw = "gradient"\n'}))
    events: list[StageEvent] = []
    res = design(spec, methods=["rational"], iterations=2, codegen=False,
                 progress=events.append)
    sim_line = [e.line() for e in events if e.stage == "simulation" and e.state == "done"]
    assert sim_line and sim_line[0].endswith("every trial in the plant condition's cover")
    tc = res.stability.law["trials_in_cover"]
    cover = res.stability.law["cover"]
    assert tc["first_left"] is None and tc["covered_trials"] == 2 and cover["margin_rad"] == 0.1
    assert tc["theta2_min_rad"] == cover["theta2_min_rad"]
    assert tc["text"] in res.stability.summary()
    assert metrics_dict(res)["stability"]["law"]["trials_in_cover"]["trials"] == 2
