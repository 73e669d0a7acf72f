"""What a gradient or norm-optimal law's plant condition covers, beside what it proves
(issue 16): ``rcopt verify --finite-trial`` puts the Lanczos estimate at the trial's own size
N next to the proven long-horizon symbol, labelled as an estimate (a lower bound of the finite
trial's norm) with its wall time; the PD law refuses the option before any work.

Oracles: the estimate is plant_condition(method="lanczos") itself (the same number, computed
independently here), its status and scope; the certificate's lines carry it without letting
it decide (the verdict and the conditions are those without it).
"""

from __future__ import annotations

import dataclasses

import pytest
from helpers import PAINTING

from rcopt.cli import main
from rcopt.law_comparison import LawConditions, law_conditions, plant_condition
from rcopt.learning.analysis import LawConvergence
from rcopt.problem import load_problem
from rcopt.simulation import learning_law
from rcopt.trial import trial_setup


def _estimate(value: float) -> LawConvergence:
    return LawConvergence(law="gradient", condition="||I - beta G_p G^T||_2 <= 1", value=value,
                          limit=1.0, margin=1.0 - value, holds=value <= 1.0,
                          scope="plant of the file", status="estimated", reason="Lanczos")


def test_the_finite_trial_line_is_labelled_an_estimate_and_does_not_decide():
    base = LawConditions(law="gradient", holds=True, checked=("c",), not_checked=("n",),
                         jacobian_norm=1.0)
    assert base.finite_trial_line() is None and base.as_dict()["finite_trial"] is None
    assert base.lines()[2:] == ["  checked: c", "  not checked: n"]
    for value, word in ((0.9999, "not refuted"), (1.02, "REFUTED")):
        lc = dataclasses.replace(base, finite_trial=_estimate(value), finite_trial_s=2.5,
                                 n_samples=6001)
        line = lc.finite_trial_line()
        assert line.startswith("finite trial (N + 1 = 6001 samples), beside the long-horizon "
                               "symbol: ||I - beta G_p G^T||_2 <= 1: ESTIMATED lower bound ")
        assert f"{value:.9g}" in line and word in line and "never prove it" in line
        assert line.endswith("(scope plant of the file; 2.5 s)")
        assert lc.lines()[3] == f"  {line}" and lc.conditions == ()  # shown, not a condition
        d = lc.as_dict()["finite_trial"]
        assert d["status"] == "estimated" and d["value"] == value and d["wall_s"] == 2.5
        assert d["n_samples"] == 6001 and d["text"] == line
    note = dataclasses.replace(base, finite_trial_note="finite trial: not analysed, as above")
    assert note.finite_trial_line() == "finite trial: not analysed, as above"
    assert note.as_dict()["finite_trial"]["text"] == note.finite_trial_line()


def test_finite_trial_is_the_lanczos_estimate_at_the_trials_size():
    """On a short painting trial (200 steps, the VM) the gradient law's conditions with
    finite_trial carry plant_condition(method="lanczos") beside the proven symbol; without
    it they are unchanged (the same conditions and lines)."""
    spec0 = load_problem(PAINTING)
    spec = dataclasses.replace(spec0, ilc=dataclasses.replace(spec0.ilc, law="gradient"))
    setup = trial_setup(spec, None, 0.2)
    plain = law_conditions(spec, setup=setup, backend="vm")
    cond = law_conditions(spec, setup=setup, backend="vm", finite_trial=True)
    assert plain.finite_trial is None and plain.finite_trial_line() is None
    assert cond.conditions[-1].status == "proven (long-horizon symbol)"
    assert [c.value for c in cond.conditions] == [c.value for c in plain.conditions]
    assert cond.holds == plain.holds and len(cond.checked) == len(plain.checked)  # timings differ
    fin = cond.finite_trial
    assert fin.status == "estimated" and fin.scope == "plant of the file"
    assert cond.n_samples == 201 and cond.finite_trial_s > 0
    again = plant_condition(learning_law(setup, backend="vm"), setup, backend="vm",
                            method="lanczos")
    assert fin.value == pytest.approx(again.value, rel=1e-9) and fin.condition == again.condition
    assert 0.9 < fin.value <= 1.0 + 1e-9  # painting's plant: not refuted at N = 200 either
    text = "\n".join(cond.lines())
    assert "beside the long-horizon symbol" in text and "ESTIMATED lower bound" in text


def test_verify_refuses_finite_trial_for_the_pd_law_before_any_work(capsys):
    assert main(["verify", "--task", str(PAINTING), "--finite-trial"]) == 2
    err = capsys.readouterr().err
    assert "--finite-trial" in err and "[ilc].law = 'pd'" in err
    assert "expected [ilc].law = 'gradient' or 'norm-optimal'" in err
