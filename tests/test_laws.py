"""The learning laws of ``[ilc].law`` wired into the problem file, the simulator and the design.

Oracles: the paper's law run through the LearningLaw interface gives the legacy loop's numbers
exactly; the norm-optimal law's monotone decrease (Amann-Owens: the error norm never
increases on the model, and the model is linearised around each measured trial) on a short
painting horizon; the gradient law's step bound; the problem file's one-line errors; the
comparison's table rebuilt from the per-trial RMS it reports.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from helpers import PAINTING

from rcopt import cli
from rcopt.errors import InputError, ProblemFileError
from rcopt.law_comparison import (
    LAW_COLUMNS,
    compare_laws,
    law_table,
    parse_laws,
    plot_law_rms,
    trials_to,
)
from rcopt.learning import GradientILC, NormOptimalILC, PDLaw
from rcopt.problem import LAWS, load_problem
from rcopt.simulation import learning_law, model_stages, simulate
from rcopt.trial import trial_setup

#: A short painting horizon (the first 0.2 s of the trial): 200 steps, on CasADi's VM.
SHORT_S = 0.2


@pytest.fixture(scope="module")
def painting():
    return load_problem(PAINTING)


@pytest.fixture(scope="module")
def short(painting):
    return trial_setup(painting, None, SHORT_S)


def with_ilc(spec, **changes):
    return dataclasses.replace(spec, ilc=dataclasses.replace(spec.ilc, **changes))


#: The norm-optimal relaxation schedule's keys painting.toml sets.
SCHEDULE_KEYS = ("relaxation_final", "relaxation_trials")


def _variant(tmp_path: Path, new_lines: str, without: tuple[str, ...] = ()) -> Path:
    """painting.toml with ``new_lines`` in its [ilc] section (in place of the file's own
    lines of the keys they set), and without its lines of the keys ``without``."""
    text = PAINTING.read_text()
    old = "iterations = 80\n"
    assert old in text
    keys = {line.split("=")[0].strip() for line in new_lines.splitlines() if "=" in line}
    keys |= set(without)
    text = "".join(line for line in text.splitlines(keepends=True)
                   if line.split("=")[0].strip() not in keys or "=" not in line)
    path = tmp_path / "variant.toml"
    path.write_text(text.replace(old, old + new_lines, 1))
    return path


# -- problem file ------------------------------------------------------------------------------


def test_painting_defaults_to_the_pd_law(painting):
    il = painting.ilc
    assert il.law == "pd" and LAWS == ("pd", "gradient", "norm-optimal")
    assert il.weight_error == (1.0, 1.0) and il.weight_input == (0.0, 0.0)
    assert il.weight_input_change == (1e-12, 1e-12)
    assert il.step_fraction == 1.0 and il.norm_iterations == 30


def test_law_keys_are_read(tmp_path):
    spec = load_problem(_variant(tmp_path, 'law = "norm-optimal"\nweight_error = [2.0, 3.0]\n'
                                 "weight_input_change = 1e-9\nweight_input = [0, 1e-6]\n"
                                 "step_fraction = 0.5\nnorm_iterations = 7\n"
                                 "relaxation = 0.25\n", without=SCHEDULE_KEYS))
    il = spec.ilc
    assert il.law == "norm-optimal" and il.weight_error == (2.0, 3.0)
    assert il.weight_input_change == (1e-9, 1e-9) and il.weight_input == (0.0, 1e-6)
    assert il.step_fraction == 0.5 and il.norm_iterations == 7 and il.relaxation == 0.25
    assert il.relaxation_final is None and il.relaxation_trials is None
    il = load_problem(PAINTING).ilc
    assert (il.relaxation, il.relaxation_final, il.relaxation_trials,
            il.relaxation_schedule) == (1.0, 0.05, 3, "step")
    il = load_problem(_variant(tmp_path, "relaxation = 0.8\nrelaxation_final = 0.2\n"
                               'relaxation_trials = 4\nrelaxation_schedule = "geometric"\n')).ilc
    assert (il.relaxation, il.relaxation_final, il.relaxation_trials,
            il.relaxation_schedule) == (0.8, 0.2, 4, "geometric")


def test_painting_and_painting_real_share_the_relaxation_schedule(painting):
    """The one norm-optimal configuration of docs/learning.md's goals, in both files; the
    law that runs stays the PD law."""
    from rcopt.problem import problems_dir

    real = load_problem(problems_dir() / "painting_real.toml").ilc
    keys = ("law", "relaxation", "relaxation_final", "relaxation_trials", "relaxation_schedule")
    assert [getattr(real, k) for k in keys] == [getattr(painting.ilc, k) for k in keys]
    assert painting.ilc.law == "pd" and painting.ilc.relaxation_final < 1.0


@pytest.mark.parametrize("lines, key, expected", [
    ('law = "newton"', "[ilc].law = 'newton'", "expected one of 'pd', 'gradient', 'norm-optimal'"),
    ("step_fraction = 2.0", "[ilc].step_fraction = 2.0", "expected a fraction below 2"),
    ("step_fraction = -1", "[ilc].step_fraction = -1", "expected a positive number"),
    ("weight_input_change = 0", "[ilc].weight_input_change = [0.0, 0.0]",
     "expected weights with weight_input_change + weight_input > 0"),
    ("weight_error = [1.0, 0.0]", "[ilc].weight_error[1] = 0.0",
     "expected a positive number in 1/rad^2 (one per joint)"),
    ("weight_input = -1e-3", "[ilc].weight_input = -0.001", "expected 2 numbers >= 0"),
    ("norm_iterations = 0", "[ilc].norm_iterations = 0", "expected a whole number >= 1"),
    ("relaxation = 1.5", "[ilc].relaxation = 1.5", "expected a step fraction in (0, 1]"),
    ("relaxation = 0", "[ilc].relaxation = 0", "expected a positive number"),
    ("relaxation_final = 1.2\nrelaxation_trials = 3", "[ilc].relaxation_final = 1.2",
     "expected a step fraction in (0, 1]"),
    ("relaxation_final = 0", "[ilc].relaxation_final = 0", "expected a positive number"),
    ("relaxation_final = 0.1", "[ilc].relaxation_trials = None",
     "expected a number of updates >= 1 with [ilc].relaxation_final = 0.1"),
    ("relaxation_trials = 3", "[ilc].relaxation_trials = 3",
     "expected no relaxation_trials without [ilc].relaxation_final"),
    ("relaxation_trials = 0\nrelaxation_final = 0.1", "[ilc].relaxation_trials = 0",
     "expected a whole number >= 1"),
    ('relaxation_schedule = "geometric"', "[ilc].relaxation_schedule = 'geometric'",
     "expected a schedule only with [ilc].relaxation_final"),
    ('relaxation_schedule = "cosine"\nrelaxation_final = 0.1\nrelaxation_trials = 2',
     "[ilc].relaxation_schedule = 'cosine'", "expected one of 'step', 'geometric'"),
    ('step_rule = "newton"', "[ilc].step_rule = 'newton'",
     "expected one of 'norm', 'line-search', 'conjugate'"),
    ('preconditioner = "inverse"', "[ilc].preconditioner = 'inverse'",
     "expected one of 'none', 'model-inverse'"),
    ('adjoint_around = "last-trial"', "[ilc].adjoint_around = 'last-trial'",
     "expected one of 'each-trial', 'first-trial'"),
    ('preconditioner = "model-inverse"', "[ilc].preconditioner = 'model-inverse'",
     "expected 'none' with step_rule = 'norm', or step_rule = 'line-search' or 'conjugate'"),
    ('step_rule = "line-search"\nadjoint_around = "first-trial"',
     "[ilc].adjoint_around = 'first-trial'", "expected 'each-trial' with preconditioner = "
     "'none'"),
    ("preconditioner_weight = 0", "[ilc].preconditioner_weight = 0",
     "expected 2 positive numbers in 1/(N m)^2"),
    ('step_rule = "line-search"\nmax_step = -1', "[ilc].max_step = -1",
     "expected a positive number (beta in (N m)^2/rad^2, a step fraction with preconditioner "
     "= 'model-inverse') or 'auto'"),
    ('step_rule = "line-search"\nmax_step = "automatic"', "[ilc].max_step = 'automatic'",
     "expected a positive number (beta"),
    ("max_step = 1e5", "[ilc].max_step = 100000.0",
     "expected no max_step with step_rule = 'norm', or step_rule = 'line-search' (the 'norm' "
     "step is fixed"),
    ('step_rule = "conjugate"\nmax_step = "auto"', "[ilc].max_step = 'auto'",
     "expected no max_step with step_rule = 'conjugate', or step_rule = 'line-search'"),
])
def test_law_keys_are_validated_in_one_line(tmp_path, capsys, lines, key, expected):
    path = _variant(tmp_path, lines + "\n", without=SCHEDULE_KEYS)
    with pytest.raises(ProblemFileError) as err:
        load_problem(path)
    text = str(err.value)
    assert text.startswith(f"{path}: {key}; {expected}"), text
    assert "\n" not in text
    assert cli.main(["check", "--task", str(path)]) == 2
    assert capsys.readouterr().err.strip().count("\n") == 0


# -- the simulator -----------------------------------------------------------------------------


def test_pd_law_through_the_interface_equals_the_paper_loop(painting, short):
    """The default path (the legacy AnticipatoryILC call) and the LearningLaw path agree."""
    legacy = simulate(painting, setup=short, iterations=4, progress=False, backend="vm")
    law = learning_law(short)
    assert isinstance(law, PDLaw)
    wired = simulate(painting, setup=short, iterations=4, progress=False, backend="vm", law=law)
    np.testing.assert_array_equal(wired.rms_rad, legacy.rms_rad)
    np.testing.assert_array_equal(wired.last.u_l, legacy.last.u_l)
    assert legacy.update_s.shape == (3,) and legacy.law_build_s == 0.0
    assert wired.learning == law.describe_gains()


def test_norm_optimal_law_in_the_simulator_decreases_monotonically(painting, short):
    """[ilc].law = "norm-optimal": each update is the Amann-Owens step on the model linearised
    around the trial just run; the norm-optimal analysis says the error norm does not increase
    (on the model; the plant has a 10 % heavier link 2), and the step with a tiny input-change
    weight is nearly the model's inverse, so the error falls by orders of magnitude."""
    spec = with_ilc(painting, law="norm-optimal")
    res = simulate(spec, setup=dataclasses.replace(short, spec=spec), iterations=5,
                   progress=False, backend="vm")
    rms = res.rms_rad
    assert all(b < a for a, b in zip(rms, rms[1:], strict=False)), rms
    assert rms[-1] < 1e-3 * rms[0], rms
    assert res.learning.startswith("norm-optimal law (Riccati sweep)")
    assert res.update_s.shape == (4,) and np.all(res.update_s > 0)
    assert res.law_build_s > 0
    assert res.summary().splitlines()[-1].startswith("learning updates: median")
    # a heavier input-change weight learns more slowly, still monotonically
    slow = with_ilc(painting, law="norm-optimal", weight_input_change=(1e-8, 1e-8))
    res_slow = simulate(slow, setup=dataclasses.replace(short, spec=slow), iterations=5,
                        progress=False, backend="vm")
    r2 = res_slow.rms_rad
    assert all(b < a for a, b in zip(r2, r2[1:], strict=False)), r2
    assert np.all(r2[1:] > rms[1:])


def test_gradient_law_in_the_simulator(painting, short):
    spec = with_ilc(painting, law="gradient", step_fraction=1.0, norm_iterations=20)
    setup = dataclasses.replace(short, spec=spec)
    law = learning_law(setup, backend="vm")
    assert isinstance(law, GradientILC) and law.step_fraction == 1.0
    res = simulate(spec, setup=setup, iterations=4, progress=False, backend="vm", law=law)
    rms = res.rms_rad
    assert all(b < a for a, b in zip(rms, rms[1:], strict=False)), rms
    assert res.learning.startswith("gradient law on the model's adjoint")


def test_gradient_option_keys_build_the_law_they_name(tmp_path, painting, short):
    """[ilc].step_rule, preconditioner, preconditioner_weight and adjoint_around reach the
    GradientILC learning_law builds; the defaults are the fixed safe step without a
    preconditioner on the exact per-trial adjoint."""
    il = painting.ilc
    assert (il.step_rule, il.preconditioner, il.adjoint_around) == ("norm", "none",
                                                                    "each-trial")
    assert il.preconditioner_weight == (1e-10, 1e-10)
    spec = load_problem(_variant(tmp_path, 'law = "gradient"\nstep_rule = "conjugate"\n'
                                 'preconditioner = "model-inverse"\n'
                                 "preconditioner_weight = [1e-9, 2e-9]\n"
                                 'adjoint_around = "first-trial"\n'))
    assert spec.ilc.step_rule == "conjugate" and spec.ilc.preconditioner == "model-inverse"
    law = learning_law(dataclasses.replace(short, spec=spec), backend="vm")
    assert isinstance(law, GradientILC) and law.step_rule == "conjugate"
    assert law.adjoint_around == "first trial" and law.preconditioner is not None
    np.testing.assert_array_equal(law.preconditioner_r, [1e-9, 2e-9])
    assert "preconditioned by H" in law.describe_gains()
    default = learning_law(dataclasses.replace(short, spec=with_ilc(painting, law="gradient")),
                           backend="vm")
    assert isinstance(default, GradientILC) and default.step_rule == "norm"
    assert default.preconditioner is None and default.adjoint_around == "each trial"


def test_preconditioned_gradient_in_the_simulator_is_monotone_and_fast(painting, short):
    """The file's preconditioned line search (model-inverse, first-trial adjoint): monotone,
    and far faster than the safe fixed step on the same trials."""
    runs = {}
    for name, ch in (("safe", {}), ("pre", dict(step_rule="line-search",
                                                 preconditioner="model-inverse",
                                                 adjoint_around="first-trial"))):
        spec = with_ilc(painting, law="gradient", **ch)
        runs[name] = simulate(spec, setup=dataclasses.replace(short, spec=spec), iterations=4,
                              progress=False, backend="vm").rms_rad
    pre = runs["pre"]
    assert all(b < a for a, b in zip(pre, pre[1:], strict=False)), pre
    assert pre[-1] < 1e-2 * runs["safe"][-1], runs


def test_model_law_sees_the_reference_without_disturbance(short):
    law = learning_law(short, "norm-optimal", backend="vm")
    assert isinstance(law, NormOptimalILC)
    st = model_stages(short)
    n, m = 2, 8  # 4 n stage entries per stage time, fixed base
    assert st.shape == (short.n_steps, 3 * m)
    for b in range(3):
        np.testing.assert_array_equal(st[:, b * m + 3 * n : b * m + 4 * n], 0.0)
    np.testing.assert_array_equal(st[:, :n], short.stages[:, :n])  # q_r at t_k
    np.testing.assert_array_equal(law.q_e, [1.0, 1.0])
    with pytest.raises(InputError, match="law"):
        learning_law(short, "newton")


# -- the comparison ----------------------------------------------------------------------------


def test_compare_laws_table_and_figure(painting, short):
    pd_run = simulate(painting, setup=short, iterations=3, progress=False, backend="vm")
    lines = []
    cmp = compare_laws(painting, ["pd", "norm-optimal"], setup=short, iterations=3,
                       backend="vm", reuse={"pd": pd_run}, progress=lines.append)
    assert list(cmp.runs) == ["pd", "norm-optimal"] and len(lines) == 2
    assert cmp.runs["pd"].simulation is pd_run  # the design's own run, not run again
    rows = law_table(cmp)
    assert len(rows) == 2 and all(len(r) == len(LAW_COLUMNS) for r in rows)
    for row, run in zip(rows, cmp.runs.values(), strict=True):
        rms = run.simulation.rms_rad
        for cell, level in zip(row[1:3], (1e-5, 1e-6), strict=True):
            hit = np.flatnonzero(rms <= level)
            assert cell == (str(hit[0] + 1) if hit.size else "-")
    assert cmp.runs["norm-optimal"].simulation.rms_rad[-1] < pd_run.rms_rad[-1]
    png = plot_law_rms(cmp)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    m = cmp.metrics()
    assert m["laws"]["pd"]["rms_rad"] == pd_run.rms_rad.tolist()


def test_parse_laws_and_trials_to():
    assert parse_laws("pd,norm-optimal") == ("pd", "norm-optimal")
    for bad in ("pd,newton", "", "pd,pd"):
        with pytest.raises(InputError, match="--laws"):
            parse_laws(bad)
    assert trials_to([1.0, 1e-5, 1e-7], 1e-5) == 2 and trials_to([1.0], 0.5) is None


def test_design_cli_passes_laws_and_refuses_a_bad_list(tmp_path, monkeypatch, capsys):
    import rcopt.pipeline
    import rcopt.report

    seen = {}

    def fake_design(spec, *, progress, laws=None, **kwargs):
        seen["laws"] = laws

        class Done:
            success = True

            def summary(self):
                return "done"

        return Done()

    monkeypatch.setattr(rcopt.pipeline, "design", fake_design)
    monkeypatch.setattr(rcopt.report, "write_report", lambda result, out, force, **kw: Path(out))
    out = tmp_path / "r"
    assert cli.main(["design", "--task", "painting", "--out", str(out), "--quiet",
                     "--laws", "pd,norm-optimal"]) == 0
    assert seen["laws"] == ("pd", "norm-optimal")
    capsys.readouterr()
    assert cli.main(["design", "--task", "painting", "--out", str(tmp_path / "s"),
                     "--laws", "pd,newton"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--laws = 'pd,newton'" in err and err.count("\n") == 0
    assert not (tmp_path / "s").exists()
    # without --laws the design runs no comparison (the default job stays as it was)
    assert cli.main(["design", "--task", "painting", "--out", str(out), "--quiet",
                     "--force"]) == 0
    assert seen["laws"] is None


@pytest.mark.slow
def test_design_with_laws_writes_one_figure_and_one_table(tmp_path):
    out = tmp_path / "report"
    code = cli.main(["design", "--task", "painting", "--methods", "rational", "--iterations",
                     "3", "--no-codegen", "--quiet", "--laws", "pd,norm-optimal",
                     "--out", str(out)])
    assert code in (0, 1)
    md = (out / "report.md").read_text()
    assert "## Learning laws" in md and "laws_rms.png" in md
    assert md.count("| norm-optimal |") == 1 and (out / "laws_rms.png").exists()
    assert (out / "laws.json").exists()


# -- rcopt verify: the law's condition -----------------------------------------------------------


@pytest.mark.parametrize("name", ["gradient", "norm-optimal"])
def test_law_conditions_say_what_is_and_is_not_checked(painting, name):
    from rcopt.law_comparison import law_conditions

    short = trial_setup(painting, None, 0.05)  # 50 steps: the dense J is 102 x 102
    spec = with_ilc(painting, law=name)
    cond = law_conditions(spec, setup=dataclasses.replace(short, spec=spec), backend="vm")
    assert cond.holds and cond.law == name
    lines = cond.lines()
    assert lines[0] == f"learning law {name}: the checked conditions hold"
    assert "the certificate's ILC analysis above is the PD law's" in lines[1]
    assert any("not checked: the finite horizon of the trial on the plant" in ln
               for ln in lines)
    plant = [c for c in cond.conditions if c.scope == "plant of the file"]
    assert len(plant) == 1 and plant[0].status == "proven (long-horizon symbol)", plant
    assert any(ln.startswith(f"  checked: {name} law, plant of the file") for ln in lines)
    if name == "norm-optimal":  # the files' schedule: every fraction it uses is named
        assert spec.ilc.relaxation_final == 0.05
        model = cond.conditions[0]
        assert model.holds and "step fractions g = 1, 0.05" in model.reason
        assert any("step fractions g = 1, 0.05, per g and joint" in ln for ln in lines)
        assert cond.conditions[-1].condition.startswith("sup sigma < 1 - margin")
    # the estimate is a lower bound of ||G||_2, close to the dense value at this horizon
    law = learning_law(dataclasses.replace(short, spec=spec), name, backend="vm")
    tm = law.trial_map if name == "gradient" else law.solver.trial_map
    from rcopt.learning import TrialPoint

    shape = (short.n_steps + 1, 2)
    pt = TrialPoint(x0=law.x0, d=np.zeros(shape), stages=law.stages, params=law.params)
    sigma = np.linalg.norm(tm.jacobian_dense(pt, np.zeros(shape)), 2)
    assert cond.jacobian_norm <= sigma * (1 + 1e-9)
    assert cond.jacobian_norm > 0.95 * sigma
    assert law_conditions(painting).checked == ()  # pd: the certificate's own analysis


def test_law_conditions_of_the_preconditioned_line_search(painting):
    """With a line-search rule the checked condition is the proven 0 < phi < 2 on the
    linearisation the steps are exact on (the first trial's with adjoint_around =
    'first-trial'), and no fixed-step line."""
    from rcopt.law_comparison import law_conditions

    short = trial_setup(painting, None, 0.05)
    spec = with_ilc(painting, law="gradient", step_rule="line-search",
                    preconditioner="model-inverse", adjoint_around="first-trial")
    cond = law_conditions(spec, setup=dataclasses.replace(short, spec=spec), backend="vm")
    assert cond.holds
    conv, plant = cond.conditions
    assert conv.status == "proven" and conv.scope == "model's linearisation around the first trial"
    assert "H^-1 G^T e" in conv.reason and plant.status == "not analysed"
    assert "set [ilc].max_step = " in plant.reason  # the bound that would be proven
    assert not any("step beta" in c for c in cond.checked)


def test_verify_prints_the_law_conditions_and_uses_them_in_the_exit_code(tmp_path, monkeypatch,
                                                                       capsys):
    import rcopt.certificate
    import rcopt.law_comparison
    from rcopt.law_comparison import LawConditions

    class Report:
        certified = True

        def summary(self):
            return "CERTIFIED (fake)"

    monkeypatch.setattr(rcopt.certificate, "certify_problem", lambda spec, **kw: Report())
    path = _variant(tmp_path, 'law = "gradient"\n')
    for holds, code in ((True, 0), (False, 1)):
        monkeypatch.setattr(rcopt.law_comparison, "law_conditions", lambda spec, h=holds:
                            LawConditions(law=spec.ilc.law, holds=h, checked=("c",),
                                          not_checked=("n",), jacobian_norm=1.0))
        assert cli.main(["verify", "--task", str(path)]) == code
        out = capsys.readouterr().out
        assert "learning law gradient" in out and "  not checked: n" in out
    # the PD law: no extra lines, the certificate decides
    assert cli.main(["verify", "--task", str(PAINTING)]) == 0
    assert "learning law" not in capsys.readouterr().out


def test_certificate_carries_the_running_law_and_never_certifies_it_on_the_pd_analysis(
        painting):
    import json

    from rcopt.certificate import certificate_dict, certify_problem
    from rcopt.law_comparison import certify_law

    def _with_law(report, spec, setup):
        return certify_law(report, spec, setup=setup, backend="vm")

    spec = with_ilc(painting, law="norm-optimal", relaxation=0.5, relaxation_final=None,
                    relaxation_trials=None)
    short_pd = trial_setup(painting, None, 0.05)
    short = dataclasses.replace(short_pd, spec=spec)
    nominal = certify_problem(painting, scope="nominal", setup=short_pd)
    # the plant scope's decision on a certified PD report (the plant parts cost seconds; the
    # law's part looks only at scope_key)
    pd = {"nominal": nominal, "plant": dataclasses.replace(nominal, scope_key="plant")}
    assert all(r.certified for r in pd.values())  # the PD law's analysis certifies ...
    assert certificate_dict(pd["nominal"])["law"]["name"] == "pd"
    assert certificate_dict(pd["nominal"])["law"]["certified"] is None
    assert _with_law(nominal, painting, short_pd) is nominal  # the PD law: unchanged
    reports = {"nominal": _with_law(certify_problem(spec, scope="nominal", setup=short), spec,
                                    short),
               "plant": _with_law(pd["plant"], spec, short)}
    for scope, certified in (("nominal", True), ("plant", False)):
        rep = reports[scope]
        law = json.loads(json.dumps(certificate_dict(rep), allow_nan=False))["law"]
        assert law["name"] == "norm-optimal" and law["certified"] is certified
        # ... but the law that runs decides: on the plant its condition is not the trial's
        assert rep.certified is certified
        assert ("NOT CERTIFIED" in rep.verdict_line()) is not certified
        model = [c for c in law["conditions"] if c["scope"] == "model's linearisation"]
        assert model and all(c["status"] == "proven" and c["holds"] for c in model)
        assert model[0]["margin"] == pytest.approx(model[0]["limit"] - model[0]["value"])
        assert "step fraction g = 0.5" in model[0]["reason"]
        plant = [c for c in law["conditions"] if c["scope"] == "plant of the file"]
        # proven for the long-horizon symbol only: holds, but never certifies the trial
        assert [c["status"] for c in plant] == ["proven (long-horizon symbol)"]
        assert plant[0]["holds"] and plant[0]["value"] < plant[0]["limit"]
        assert "the finite trial is not covered" in plant[0]["reason"]
        assert any(r.startswith("learning law norm-optimal (plant of the file)")
                   for r in rep.reasons) is not certified
        if not certified:  # the reason says why a condition that holds does not certify
            why = " ".join(r for r in rep.reasons if "(plant of the file)" in r)
            assert "holds for the long-horizon symbol of the frozen loop only" in why
            assert "proven (long-horizon symbol), not proven" not in why
        assert "learning law that runs         norm-optimal" in rep.summary()
        if not certified:  # the law's line says why in a few words, the condition's line too
            head = next(x for x in rep.summary().splitlines() if "learning law that runs" in x)
            assert "NOT CERTIFIED for" in head and "the condition on the plant of the file " \
                "holds for the long-horizon symbol of the frozen loop only" in head
            assert "holds (proven (long-horizon symbol): does not certify)" in rep.summary()
            assert all(len(r) < 300 for r in rep.reasons)
    # the gradient law's step bound is estimated, not proven: not certified even on the model
    grad = with_ilc(painting, law="gradient")
    rep = _with_law(pd["nominal"], grad, dataclasses.replace(short_pd, spec=grad))
    assert not rep.certified and "estimated, not proven" in " ".join(rep.reasons)


@pytest.mark.slow
def test_the_files_norm_optimal_schedule_meets_both_goals_of_docs_learning(painting):
    """Issue 16's goals with the one law and schedule painting.toml and painting_real.toml
    share (80 trials, the files' draws): the PD law's trial-80 error on painting within 10
    trials, and a floor below the PD law's on painting_real (docs/learning.md)."""
    from rcopt.problem import problems_dir

    real = load_problem(problems_dir() / "painting_real.toml")
    out = {}
    for key, spec in (("ideal", painting), ("real", real)):
        setup = trial_setup(spec)
        nopt = with_ilc(spec, law="norm-optimal")
        out[key] = (simulate(spec, setup=setup, progress=False),
                    simulate(nopt, setup=dataclasses.replace(setup, spec=nopt), progress=False))
    pd, nopt = out["ideal"]
    assert pd.n_trials == nopt.n_trials == 80
    reached = trials_to(nopt.rms_rad, pd.rms_rad[-1])
    assert reached is not None and reached <= 10, reached
    pd, nopt = out["real"]
    assert nopt.error_floor_rad < pd.error_floor_rad, (nopt.error_floor_rad, pd.error_floor_rad)


# -- what a law sees: measurements only --------------------------------------------------------


def test_model_law_reads_only_measurements(monkeypatch):
    """TrialData's contract: the law gets the measured error, its own u_l and the observer's
    estimate, never the simulator's truth. Perturbing only the truth (the true state, the
    true error and the true lumped disturbance tau_d the rollout reports) leaves every
    TrialData a law receives, and so its update, unchanged; the law's operating point is the
    observer's estimate tau_hat of the trial."""
    import rcopt.simulation as simulation
    from rcopt.learning import TrialData

    spec = load_problem(PAINTING.with_name("painting_real.toml"))
    spec = with_ilc(spec, law="norm-optimal")
    setup = trial_setup(spec, None, 0.1)
    lay = simulation.ClosedLoopRollout(setup.plant, setup.model, observer_form=setup.observer_form,
                                       n_steps=setup.n_steps, sample_time_s=setup.sample_time_s,
                                       sensing=True, backend="vm").layout
    assert lay.sensing
    original = simulation.ClosedLoopRollout.run

    def run(perturb):
        seen: list[TrialData] = []
        # linearised around every trial, so each update reads its trial's operating point
        law = dataclasses.replace(learning_law(setup, backend="vm"), relinearise_every=1)

        def fake_run(self, *args, **kw):
            x, sig, sums = original(self, *args, **kw)
            if perturb:
                x[:, : 2 * lay.n] += 0.25  # the true q, dq
                for name in ("e", "de", "tau_d"):
                    sig[lay.signal(name), :] += 7.0
            return x, sig, sums

        class Recording:
            def __getattr__(self, name):
                return getattr(law, name)

            def update(self, state, trial):
                seen.append(trial)
                return law.update(state, trial)

        monkeypatch.setattr(simulation.ClosedLoopRollout, "run", fake_run)
        res = simulate(spec, setup=setup, iterations=3, progress=False, backend="vm",
                       law=Recording())
        monkeypatch.setattr(simulation.ClosedLoopRollout, "run", original)
        return res, seen

    base, seen = run(False)
    pert, seen_p = run(True)
    assert {f.name for f in dataclasses.fields(TrialData)} == {"e", "de", "u_l", "tau_hat"}
    assert len(seen) == len(seen_p) == 2
    for a, b in zip(seen, seen_p, strict=True):
        for name in ("e", "de", "u_l", "tau_hat"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(base.last.u_l, pert.last.u_l)
    # what the law saw is the controller's: the measured error and its observer's estimate
    first = base.first
    np.testing.assert_array_equal(seen[0].e, setup.q_r - first.q_m)
    np.testing.assert_array_equal(seen[0].tau_hat, first.tau_hat)
    assert np.max(np.abs(first.tau_hat - first.tau_d)) > 1e-3  # truth and estimate differ


# -- the gradient law's products at one point: the tape ---------------------------------------

def _gradient_law(painting, short, **changes):
    spec = with_ilc(painting, law="gradient", **changes)
    return learning_law(dataclasses.replace(short, spec=spec), backend="vm")


def _point(law, rng):
    from rcopt.learning import TrialPoint

    shape = (law.n_samples, 2)
    return (TrialPoint(x0=law.x0, d=0.5 * rng.standard_normal(shape), stages=law.stages,
                       params=law.params), 2.0 * rng.standard_normal(shape))


def test_tape_products_equal_the_vjp_the_jvp_and_finite_differences(painting, short):
    """vjp_and_tape / jvp_from_tape (the derivative sweeps from the forward sweep's tape, no
    primal step computed again) give the products of vjp and jvp at the same point to
    round-off, and J v agrees with central differences of the trial map."""
    law = _gradient_law(painting, short, step_rule="line-search")
    tm = law.trial_map
    assert tm.n_tape > 0  # the law built the tape sweeps when it was made
    rng = np.random.default_rng(21)
    pt, u = _point(law, rng)
    w, v = rng.standard_normal(u.shape), rng.standard_normal(u.shape)
    g, tape = tm.vjp_and_tape(pt, u, w)
    g_ref = tm.vjp(pt, u, w)
    np.testing.assert_allclose(g, g_ref, rtol=0, atol=1e-12 * np.abs(g_ref).max())
    np.testing.assert_allclose(tape.states, tm.states(pt, u), rtol=0, atol=1e-12)
    jv = tm.jvp_from_tape(pt, u, tape, v)
    jv_ref = tm.jvp(pt, u, v)
    np.testing.assert_allclose(jv, jv_ref, rtol=0, atol=1e-12 * np.abs(jv_ref).max())
    h = 1e-4
    fd = (tm.error(pt, u + h * v) - tm.error(pt, u - h * v)) / (2 * h)
    np.testing.assert_allclose(jv, fd, rtol=0, atol=1e-6 * np.abs(fd).max())
    assert np.vdot(jv, w) == pytest.approx(np.vdot(v, g), rel=1e-11)  # <J v, w> = <v, J^T w>
    with pytest.raises(InputError, match="tape has states"):
        tm.jvp_from_tape(pt, u, dataclasses.replace(tape, values=tape.values[:, 1:]), v)


def test_inverse_hessian_sweep_equals_the_norm_optimal_feedforward(painting, short):
    """The preconditioner's own sweep (e = 0, u_l = 0 written out) gives the value of
    NormOptimalSolver.apply_inverse_hessian, the general feed-forward, to round-off."""
    law = _gradient_law(painting, short, step_rule="line-search",
                        preconditioner="model-inverse")
    pre = law.preconditioner
    rng = np.random.default_rng(22)
    pt, u = _point(law, rng)
    gains = pre.gains(pt, u, law.preconditioner_q_e, law.preconditioner_r, 0.0)
    for _ in range(2):  # the second call reuses the reversed tables of the same gains
        g = rng.standard_normal(u.shape)
        ref = pre.apply_inverse_hessian(gains, g)
        np.testing.assert_allclose(law._inverse_hessian.apply(gains, g), ref, rtol=0,
                                   atol=1e-11 * np.abs(ref).max())
    with pytest.raises(InputError, match="g has shape"):
        law._inverse_hessian.apply(gains, g[1:])


@pytest.mark.parametrize("changes", [
    dict(step_rule="line-search"),
    dict(step_rule="conjugate"),
    dict(step_rule="line-search", preconditioner="model-inverse"),
    dict(step_rule="conjugate", preconditioner="model-inverse"),
    dict(step_rule="conjugate", preconditioner="model-inverse", adjoint_around="first-trial"),
], ids=["line-search", "conjugate", "line-search-pre", "conjugate-pre", "conjugate-pre-first"])
def test_line_search_updates_equal_their_formula(painting, short, changes):
    """Three updates of each line-search option equal the law's formula evaluated with the
    trial map's plain products (vjp, jvp at the point; apply_inverse_hessian), to 1e-9
    relative: the tape and the preconditioner's sweep change the cost, not the update."""
    from rcopt.learning._operator import inner

    law = _gradient_law(painting, short, **changes)
    tm, pre = law.trial_map, law.preconditioner
    rng = np.random.default_rng(23)
    s = law.initial_state(law.n_samples)
    gains = g_prev = z_prev = p_prev = None
    for _ in range(3):
        pt, _ = _point(law, rng)
        e = 1e-3 * rng.standard_normal(s.u_l.shape)
        u = s.u_l
        if pre is not None and gains is None:
            gains = pre.gains(pt, u, law.preconditioner_q_e, law.preconditioner_r, 0.0)
        first = law.adjoint_around == "first trial"
        g = pre.vjp_from_gains(gains, e) if first else tm.vjp(pt, u, e)
        z = g if pre is None else pre.apply_inverse_hessian(gains, g)
        p = z
        if law.step_rule == "conjugate" and p_prev is not None:
            p = z + max(0.0, inner(g - g_prev, z) / inner(g_prev, z_prev)) * p_prev
            if not inner(g, p) > 0.0:
                p = z
        Gp = pre.jvp_from_gains(gains, p) if first else tm.jvp(pt, u, p)
        beta = law.step_fraction * inner(g, p) / inner(Gp, Gp)
        s = law.update(s, _trial_data(e, u, pt.d))
        assert s.step_size == pytest.approx(beta, rel=1e-9)
        np.testing.assert_allclose(s.u_l, u - beta * p, rtol=0,
                                   atol=1e-9 * np.abs(beta * p).max())
        g_prev, z_prev, p_prev = g, z, p


_STATE_FIELDS = ("u_l", "gradient", "direction", "preconditioned")


def _assert_same_state(got, ref):
    """Two GradientStates equal to 1e-9 relative (arrays: of their largest entry)."""
    for name in _STATE_FIELDS:
        a, b = getattr(got, name), getattr(ref, name)
        assert (a is None) == (b is None), name
        if b is not None:
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * np.abs(b).max(), err_msg=name)
    assert got.step_size == pytest.approx(ref.step_size, rel=1e-9)
    assert got.predicted_decrease == pytest.approx(ref.predicted_decrease, rel=1e-9)
    assert (got.preconditioner_gains is None) == (ref.preconditioner_gains is None)
    if ref.preconditioner_gains is not None:  # the same first-trial linearisation
        np.testing.assert_array_equal(got.preconditioner_gains.K, ref.preconditioner_gains.K)


@pytest.mark.parametrize("changes", [
    dict(step_rule="line-search"),
    dict(step_rule="conjugate"),
    dict(step_rule="line-search", preconditioner="model-inverse"),
    dict(step_rule="conjugate", preconditioner="model-inverse"),
], ids=["line-search", "conjugate", "line-search-pre", "conjugate-pre"])
def test_fused_update_equals_the_separate_sweeps(painting, short, changes):
    """The update around each trial as one CasADi function (forward sweep with the tape,
    reverse sweep, H^-1 g, direction, tangent sweep, dot products) gives the state of the
    separate calls (vjp_and_tape, apply, jvp_from_tape, numpy's dot products), every field
    to 1e-9, over three updates (the conjugate rules carry g, z and p from one to the next)."""
    law = _gradient_law(painting, short, **changes)
    assert law._update_function is not None  # the fused path is the one update() takes
    rng = np.random.default_rng(25)
    s = law.initial_state(law.n_samples)
    for _ in range(3):
        pt, _ = _point(law, rng)
        e = 1e-3 * rng.standard_normal(s.u_l.shape)
        ref = law._line_search_update(s, pt, e)
        got = law.update(s, _trial_data(e, s.u_l, pt.d))
        _assert_same_state(got, ref)
        s = got


def test_fused_conjugate_update_restarts_as_the_separate_one(painting, short):
    """A previous direction that makes z + gamma p_prev an ascent direction: both paths
    restart with p = z (here gamma = 2 and p_prev = -100 g)."""
    law = _gradient_law(painting, short, step_rule="conjugate")
    rng = np.random.default_rng(26)
    pt, u = _point(law, rng)
    e = 1e-3 * rng.standard_normal(u.shape)
    g = law.trial_map.vjp(pt, u, e)
    s = dataclasses.replace(law.initial_state(law.n_samples), u_l=u, gradient=0.5 * g,
                            direction=-100.0 * g)
    got = law.update(s, _trial_data(e, u, pt.d))
    _assert_same_state(got, law._line_search_update(s, pt, e))
    np.testing.assert_allclose(got.direction, g, rtol=0, atol=1e-9 * np.abs(g).max())


def test_fused_norm_update_is_the_vjp_step(painting, short):
    """The default rule's update by the tape's forward and reverse sweeps in one function:
    u_l - beta G^T e with G^T e of TrialMap.vjp (1e-9), beta from the first update."""
    law = _gradient_law(painting, short)
    assert law._update_function is not None
    rng = np.random.default_rng(27)
    s = law.initial_state(law.n_samples)
    for _ in range(2):
        pt, _ = _point(law, rng)
        e = 1e-3 * rng.standard_normal(s.u_l.shape)
        new = law.update(s, _trial_data(e, s.u_l, pt.d))
        g = law.trial_map.vjp(pt, s.u_l, e)
        np.testing.assert_allclose(new.u_l, s.u_l - new.step_size * g, rtol=0,
                                   atol=1e-9 * np.abs(new.step_size * g).max())
        s = new


@pytest.mark.parametrize("reverse", [False, True], ids=["forward", "backward"])
def test_accumulate_equals_a_loop_over_the_steps(reverse):
    """accumulate: the step carried over N steps (N > base, so a tower of two levels and a
    remainder), forwards or backwards in time, equals the plain Python loop; forwards it
    equals CasADi's own mapaccum; with last_only it keeps the last accumulator alone, the
    same values bit for bit."""
    import casadi as ca

    from rcopt.learning._trial_map import accumulate

    a, x, c = ca.SX.sym("a", 2), ca.SX.sym("x"), ca.SX.sym("c")
    f = ca.Function("f", [a, x, c], [ca.vertcat(0.5 * a[0] + c * x, 0.9 * a[1] + x * a[0]),
                                     a[0] * x])
    N = 23
    xs = np.random.default_rng(28).standard_normal((1, N))
    A, O = accumulate("F", f, N, reverse=reverse, fixed=(2,), base=4)([1.0, 0.5], xs, 2.0)
    acc, A_ref, O_ref = np.array([1.0, 0.5]), np.zeros((2, N)), np.zeros(N)
    for k in (range(N - 1, -1, -1) if reverse else range(N)):
        O_ref[k] = acc[0] * xs[0, k]
        acc = np.array([0.5 * acc[0] + 2.0 * xs[0, k], 0.9 * acc[1] + xs[0, k] * acc[0]])
        A_ref[:, k] = acc
    np.testing.assert_allclose(np.array(A), A_ref, rtol=1e-14)
    np.testing.assert_allclose(np.array(O).ravel(), O_ref, rtol=1e-14)
    if not reverse:
        A_m, O_m = f.mapaccum("M", N, [0], [0])([1.0, 0.5], xs, 2.0)
        np.testing.assert_array_equal(np.array(A), np.array(A_m))
        np.testing.assert_array_equal(np.array(O), np.array(O_m))
    # last_only (the sweeps of the gradient update and the inverse Hessian): the accumulator
    # the last step returned, and every other output, bit for bit those of the stacked form
    A_l, O_l = accumulate("L", f, N, reverse=reverse, fixed=(2,), base=4, last_only=True)(
        [1.0, 0.5], xs, 2.0)
    assert A_l.shape == (2, 1)
    np.testing.assert_array_equal(np.array(A_l).ravel(), np.array(A)[:, 0 if reverse else -1])
    np.testing.assert_array_equal(np.array(O_l), np.array(O))


def test_addition_theorems_keep_the_step_and_drop_a_third_of_its_sines(painting, short,
                                                                       monkeypatch):
    """_trig_of_sums: the painting model's RK4 step with sin/cos(q1 + q2) from those of q1
    and q2 gives the step's outputs to round-off at seeded points; the forward sweep with
    the tape then takes 8 sines and 8 cosines (sincos pairs) instead of 12 each, and its tape
    has 40 values instead of 48."""
    import casadi as ca

    from rcopt.learning import _trial_map

    law = _gradient_law(painting, short, step_rule="line-search")
    tm = law.trial_map
    rollout = tm._tape_parts[0]
    step = rollout.step
    fast = _trial_map._trig_of_sums(step)
    rng = np.random.default_rng(29)
    for _ in range(3):
        vals = [rng.uniform(-3, 3, step.nnz_in(i)) for i in range(step.n_in())]
        for a, b in zip(step(*vals), fast(*vals), strict=True):
            a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-13 * max(1.0, np.abs(a).max()))

    def trig(f):
        ops = [f.instruction_id(k) for k in range(f.n_instructions())]
        return ops.count(ca.OP_SIN), ops.count(ca.OP_COS), f.size1_out(1)

    assert trig(tm._build_taped_step(rollout)[0]) == (8, 8, 40)
    monkeypatch.setattr(_trial_map, "_trig_of_sums", lambda f: f)
    assert trig(tm._build_taped_step(rollout)[0]) == (12, 12, 48)


def _trial_data(e, u, d):
    from rcopt.learning import TrialData

    return TrialData(e=e, de=np.zeros_like(e), u_l=u, tau_hat=d)


def test_a_step_with_a_call_has_no_tape_and_the_law_keeps_its_plain_products(painting, short,
                                                                             monkeypatch):
    """The tape replays scalar operations only: a step with a call to another function (an
    OP_CALL instruction) is refused by _split_at_tape, enable_tape returns False, and the
    line-search law takes G^T e and G p by the plain sweeps, with the same update."""
    import casadi as ca

    from rcopt.learning import _trial_map

    x = ca.SX.sym("x")
    inner_fun = ca.Function("inner_fun", [x], [ca.sin(x)], {"never_inline": True})
    y, dy = ca.SX.sym("y"), ca.SX.sym("dy")
    called = ca.Function("called", [y, dy], [inner_fun(y) * dy])
    with pytest.raises(NotImplementedError, match="not a unary or binary"):
        _trial_map._split_at_tape(called, {1}, {0})
    law = _gradient_law(painting, short, step_rule="line-search")
    rng = np.random.default_rng(24)
    pt, u = _point(law, rng)
    e = 1e-3 * rng.standard_normal(u.shape)
    s0 = dataclasses.replace(law.initial_state(law.n_samples), u_l=u)
    with_tape = law.update(s0, _trial_data(e, u, pt.d))

    def refuse(*args, **kw):
        raise NotImplementedError("a call")

    monkeypatch.setattr(_trial_map.TrialMap, "_build_taped_step", refuse)
    plain = _gradient_law(painting, short, step_rule="line-search")
    assert not plain.trial_map.enable_tape() and not plain._tape
    with pytest.raises(InputError, match="has no tape"):
        plain.trial_map.vjp_and_tape(pt, u, e)
    without = plain.update(s0, _trial_data(e, u, pt.d))
    assert without.step_size == pytest.approx(with_tape.step_size, rel=1e-9)
    np.testing.assert_allclose(without.u_l, with_tape.u_l, rtol=0,
                               atol=1e-9 * np.abs(with_tape.u_l - u).max())


def test_a_replay_that_differs_from_the_step_is_refused(painting, short, monkeypatch):
    """enable_tape checks the replayed step, its adjoint and its tangent against the step at a
    seeded point: a replay that differs (here one tape value scaled) gives no tape."""
    from rcopt.learning import _trial_map

    split = _trial_map._split_at_tape

    def wrong(*args, **kw):
        inputs, tape, tape_symbols, prim, der = split(*args, **kw)
        return inputs, [1.5 * tape[0], *tape[1:]], tape_symbols, prim, der

    monkeypatch.setattr(_trial_map, "_split_at_tape", wrong)
    law = _gradient_law(painting, short, step_rule="line-search")
    assert not law.trial_map.enable_tape() and not law._tape


# -- the line search's step bound ([ilc].max_step) ---------------------------------------------


def test_max_step_keys_build_the_law_and_the_default_does_not_cut(tmp_path, painting, short):
    """[ilc].max_step reaches the GradientILC (a number as it is, "auto" as the largest step
    the plant condition proves, named in the description); without it no step is cut and the
    trials are the same as with a bound no step reaches, to the last bit."""
    spec = load_problem(_variant(tmp_path, 'law = "gradient"\nstep_rule = "line-search"\n'
                                 "max_step = 2e4\n"))
    assert spec.ilc.max_step == 2e4
    law = learning_law(dataclasses.replace(short, spec=spec), backend="vm")
    assert law.max_step == 2e4 and "each step cut to beta <= 20000" in law.describe_gains()
    auto = with_ilc(painting, law="gradient", step_rule="line-search", max_step="auto")
    law = learning_law(dataclasses.replace(short, spec=auto), backend="vm")
    assert law.max_step > 1e5 and "'auto': the largest step" in law.describe_gains()
    assert learning_law(dataclasses.replace(short, spec=with_ilc(
        painting, law="gradient", step_rule="line-search")), backend="vm").max_step is None
    runs = []
    for bound in (None, 1e300):
        sp = with_ilc(painting, law="gradient", step_rule="line-search", max_step=bound)
        runs.append(simulate(sp, setup=dataclasses.replace(short, spec=sp), iterations=4,
                             progress=False, backend="vm"))
    np.testing.assert_array_equal(runs[0].rms_rad, runs[1].rms_rad)
    assert runs[0].steps_clamped == () and runs[0].step_sizes.size == 3
    # the trials are checked against the plant condition's cover only where it is proven
    assert runs[0].cover_check is None and runs[1].cover_check is not None
    with pytest.raises(InputError, match="max_step = 1.0 with step_rule = 'conjugate'"):
        dataclasses.replace(law, step_rule="conjugate", max_step=1.0)


@pytest.mark.parametrize("pre", [False, True], ids=["euclidean", "model-inverse"])
def test_clamped_steps_never_exceed_the_bound(painting, short, pre):
    """With max_step the step is min(phi x the exact step, max_step): never above the bound,
    cut where the exact step exceeds it (the state says so), the update u - beta p with the
    cut beta, and the simulator lists the updates it cut."""
    ch = dict(step_rule="line-search", **({"preconditioner": "model-inverse"} if pre else {}))
    free = _gradient_law(painting, short, **ch)
    rng = np.random.default_rng(31)
    pt, _ = _point(free, rng)
    e = 1e-3 * rng.standard_normal((free.n_samples, 2))
    s0 = free.initial_state(free.n_samples)
    exact = free.update(s0, _trial_data(e, s0.u_l, pt.d))
    assert not exact.clamped and exact.exact_step == exact.step_size
    bound = 0.4 * exact.step_size
    cut = dataclasses.replace(free, max_step=bound)
    got = cut.update(s0, _trial_data(e, s0.u_l, pt.d))
    assert got.clamped and got.step_size == bound and got.exact_step == exact.step_size
    np.testing.assert_allclose(got.u_l, -bound * exact.direction, rtol=0,
                               atol=1e-12 * np.abs(bound * exact.direction).max())
    loose = dataclasses.replace(free, max_step=2.0 * exact.step_size)
    same = loose.update(s0, _trial_data(e, s0.u_l, pt.d))
    assert not same.clamped
    np.testing.assert_array_equal(same.u_l, exact.u_l)
    spec = with_ilc(painting, law="gradient", max_step=bound, **ch)
    sim = simulate(spec, setup=dataclasses.replace(short, spec=spec), iterations=4,
                   progress=False, backend="vm")
    assert np.all(sim.step_sizes <= bound) and sim.step_sizes.size == 3
    assert set(sim.steps_clamped) == {i + 1 for i, b in enumerate(sim.step_sizes) if b == bound}
    assert sim.steps_clamped and "steps cut to [ilc].max_step at" in sim.summary()
    assert sim.metrics()["steps_clamped"] == list(sim.steps_clamped)
    cmp = compare_laws(spec, ["gradient"], setup=dataclasses.replace(short, spec=spec),
                       iterations=2, backend="vm")
    assert cmp.metrics()["laws"]["gradient"]["steps_clamped"] == [1]


@pytest.mark.parametrize("changes, status, words", [
    (dict(step_rule="line-search"), "not analysed", "set [ilc].max_step = "),
    (dict(step_rule="line-search", max_step="auto"), "proven (long-horizon symbol)",
     "convexity"),
    (dict(step_rule="line-search", max_step=1e7), "proven (long-horizon symbol)",
     "the largest bound proven: "),
    (dict(step_rule="line-search", preconditioner="model-inverse", max_step=1.5),
     "proven (long-horizon symbol)", "the norm-optimal update with the step as its fraction"),
    (dict(step_rule="line-search", preconditioner="model-inverse", max_step=2.5),
     "not analysed", "expected max_step < 2"),
    (dict(step_rule="conjugate"), "not analysed", "carries the earlier trials' errors"),
], ids=["no-bound", "auto", "too-large", "pre-auto", "pre-too-large", "conjugate"])
def test_the_line_search_plant_condition_with_and_without_a_step_bound(painting, short, changes,
                                                                         status, words):
    """plant_condition of the line search: proven for every step in (0, max_step] with a
    bound ("auto": the largest proven), refused with a bound above it (and the largest
    proven named), not analysed without one (the reason says how to get a proof) and for
    conjugate directions."""
    from rcopt.law_comparison import plant_condition

    spec = with_ilc(painting, law="gradient", **changes)
    setup = dataclasses.replace(short, spec=spec)
    law = learning_law(setup, backend="vm")
    cond = plant_condition(law, setup, backend="vm")
    assert cond.status == status and words in cond.reason, cond.reason
    assert cond.law == "gradient" and cond.scope == "plant of the file"
    assert cond.holds == (changes.get("max_step") in ("auto", 1.5))
    if cond.holds:
        assert cond.value < cond.limit == 1.0 - 1e-3
        assert cond.details.configurations.cos_range != (-1.0, 1.0)  # the trial's cover


def test_the_bound_the_plant_condition_proves_makes_a_rising_line_search_monotone(painting):
    """A plant 0.25 x the model (both links): the preconditioned line search without a bound
    lets the error rise from trial to trial; cut to a bound the plant condition proves, every
    trial's error is below the one before (docs/learning.md measures the full trial)."""
    from rcopt.learning.plant_symbol import largest_proven_step, reference_cover

    r = painting.robot
    light = dataclasses.replace(painting, plant=dataclasses.replace(
        painting.plant, masses=tuple(0.25 * m for m in r.masses),
        inertias=tuple(0.25 * i for i in r.inertias)))
    base = with_ilc(light, law="gradient", step_rule="line-search",
                    preconditioner="model-inverse")
    setup = trial_setup(base, None, 0.5)
    q, dq, _ = setup.reference_half
    found = largest_proven_step(base, "norm-optimal", r=base.ilc.preconditioner_weight,
                                configurations=reference_cover(q, dq, 0.5 * setup.sample_time_s),
                                rtol=0.25, max_cells=50_000)
    assert found.step is not None and found.step < 1.0 and found.analysis.holds
    runs = {}
    for bound in (None, found.step):
        spec = with_ilc(base, max_step=bound)
        runs[bound] = simulate(spec, setup=dataclasses.replace(setup, spec=spec),
                               iterations=12, progress=False, backend="vm")
    free, cut = runs[None].rms_rad, runs[found.step].rms_rad
    assert np.max(free[1:] / free[:-1]) > 1.05, free  # the unbounded steps let it grow
    assert np.all(cut[1:] < cut[:-1]) and cut[-1] < 0.05 * cut[0], cut
    assert runs[found.step].steps_clamped  # the bound was what made the difference


def test_auto_step_bound_is_for_the_set_when_there_is_one(painting, monkeypatch):
    """max_step = "auto" asks largest_proven_step for the plant of the file, or for every
    plant of [uncertainty] when the file has one; without a proven step the law is refused
    with the file, the key and what is expected."""
    from rcopt.learning import plant_symbol
    from rcopt.problem import problems_dir

    asked = []

    def fake(spec, law, *, scope, **options):
        asked.append((law, scope))
        return plant_symbol.ProvenStep(law=law, step=None if law == "norm-optimal" else 1e3,
                                       limit=2.0, analysis=None, evaluations=0,
                                       reason="no step is proven, however small", elapsed_s=0.0)

    monkeypatch.setattr(plant_symbol, "largest_proven_step", fake)
    t = np.linspace(0.0, 1.0, 11)
    q = np.stack([t, -1.0 - 0.5 * t], axis=1)
    ref = (q, np.gradient(q, t, axis=0))
    sweep = load_problem(problems_dir() / "painting_sweep.toml")
    assert sweep.uncertainty is not None and painting.uncertainty is None
    for spec, scope in ((painting, "plant of the file"), (sweep, "uncertainty set")):
        auto = with_ilc(spec, law="gradient", step_rule="line-search", max_step="auto")
        step, note = plant_symbol.gradient_max_step(auto, *ref)
        assert step == 1e3 and asked[-1] == ("gradient", scope)
        assert ("every plant of [uncertainty]" in note) == (scope == "uncertainty set")
    pre = with_ilc(painting, law="gradient", step_rule="line-search", max_step="auto",
                   preconditioner="model-inverse")
    with pytest.raises(InputError) as err:
        plant_symbol.gradient_max_step(pre, *ref)
    assert str(err.value).startswith(f"{painting.source}: [ilc].max_step = 'auto': no step "
                                     "bound is proven for the plant of the file")
    assert "expected plants the condition covers, or a number for max_step" in str(err.value)


def test_the_finite_trial_estimate_of_a_bounded_line_search_is_at_its_bound(painting, short):
    """plant_condition(method="lanczos") (rcopt verify --finite-trial) of a line search along
    G^T e with max_step: the estimate of ||I - beta G_p G^T|| at beta = max_step (convex in
    beta, 1 at 0: its value there covers every smaller step), status "estimated"; along the
    preconditioned direction, or without a bound, not analysed."""
    from rcopt.law_comparison import plant_condition

    for changes, status, words in (
            (dict(max_step=5e4), "estimated", "at the line search's largest step beta = "
             "max_step = 50000"),
            (dict(max_step=1.0, preconditioner="model-inverse"), "not analysed",
             "the preconditioned H^-1 G^T e"),
            (dict(), "not analysed", "[ilc].max_step is not set")):
        spec = with_ilc(painting, law="gradient", step_rule="line-search", **changes)
        setup = dataclasses.replace(short, spec=spec)
        cond = plant_condition(learning_law(setup, backend="vm"), setup, backend="vm",
                               method="lanczos", lanczos_steps=10)
        assert cond.status == status and words in cond.reason, cond.reason
