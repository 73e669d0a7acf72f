"""No error floor is claimed while the learning's RMS error is still falling."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rcopt.problem import load_problem, problems_dir
from rcopt.simulation import (
    FLOOR_FRACTION,
    FLOOR_TREND_T,
    FLOOR_WITHIN,
    error_floor,
    floor_trend,
    simulate,
    still_falling,
)


def test_still_falling_on_known_sequences():
    settled = [1.0, 0.5, 0.2, 0.105, 0.1, 0.1, 0.09, 0.1, 0.1, 0.1]
    assert not still_falling(settled)
    geo = 2.0 ** -np.arange(20.0)  # halves every trial: the median of the last 4 is no floor
    assert still_falling(geo)
    assert error_floor(geo)[0] > geo[-1]
    slow = 1.0 - 0.001 * np.arange(20.0)  # falls every trial, by less than 10 % over the last 4
    assert not still_falling(slow)
    noisy = 1e-4 * (1 + 0.1 * np.cos(np.arange(20.0) * 2.1))  # settled, fluctuating
    assert not still_falling(noisy)
    assert still_falling([1.0, 0.47])  # two trials: the second fell by 53 %
    assert not still_falling([1.0])
    assert not still_falling([1.0, np.nan])


@pytest.mark.parametrize("iterations", [2, 6])
def test_summary_says_not_reached_while_falling(iterations):
    spec = load_problem(problems_dir() / "painting.toml")
    res = simulate(spec, iterations=iterations, progress=False)
    assert np.all(np.diff(res.rms_rad) < 0)  # the PD law on painting falls every trial
    assert not res.floor_reached and res.metrics()["floor_reached"] is False
    text = res.summary()
    assert "error floor not reached (still falling" in text and "reached within" not in text


def _old_rule(rms, fraction=FLOOR_FRACTION, within=FLOOR_WITHIN):
    """The rule before the trend: a fall at every one of the floor's trials and by more than
    the band over them."""
    e = np.asarray(rms, dtype=float)
    k = min(max(1, int(np.ceil(fraction * e.size - 1e-9))), e.size - 1)
    window = e[-k - 1:]
    return bool(np.all(np.diff(window) < 0) and window[-1] < window[0] / (1.0 + within))


def test_noisy_run_still_falling_is_no_floor():
    """A run that falls 11 % over the floor's 17 trials with 1 % scatter per trial (the
    gradient law on painting_real: 1.05 % about its trend) does not fall at every trial, so
    the rule of a fall at each trial claimed a floor; the trend does not."""
    rng = np.random.default_rng(16)
    i = np.arange(80.0)
    rms = 2e-3 * 0.89 ** (i / 16) * np.exp(0.01 * rng.standard_normal(80))
    window = rms[-17:]
    assert np.any(np.diff(window) > 0)  # noise: not a fall at every trial
    assert 1 - window[-1] / window[0] > 0.1
    assert not _old_rule(rms)  # what the audit found
    assert still_falling(rms)
    trend = floor_trend(rms)
    assert trend.trials == 17 and trend.fall == pytest.approx(0.11, abs=0.02)
    assert trend.t_stat < -FLOOR_TREND_T
    assert error_floor(rms)[0] > rms[-1]  # the median lies above where the error is going


def test_settled_noisy_runs_stay_settled():
    """Settled runs with painting_real's scatter (about 6 % per trial about the floor) and with
    three times it: no fall at all, so the trend's t statistic is Student's t with 15 degrees of
    freedom and below -3 in 0.45 % of runs; the band test lets through fewer still."""
    rng = np.random.default_rng(2021)
    approach = 1.7e-3 * 0.5 ** np.arange(10.0)
    for scatter in (0.06, 0.18):
        flagged = 0
        for _ in range(400):
            rms = np.concatenate([approach, 8.4e-5 * np.exp(scatter * rng.standard_normal(70))])
            rms[:10] = np.maximum(rms[:10], 8.4e-5)
            flagged += still_falling(rms)
        assert flagged <= 4, (scatter, flagged)  # 0.45 % of 400 is 1.8
    # a fitted fall above the band that the scatter explains: not falling (it is without the
    # t test)
    noisy = 1e-4 * (1 + 0.1 * np.cos(np.arange(20.0) * 2.1))
    assert floor_trend(noisy).fall < 0.1
    wavy = [1.0, 0.8, 0.5, 0.3, 0.2] + [0.1] * 10 + [0.11, 0.125, 0.09, 0.105, 0.092]
    tr = floor_trend(wavy)  # the last 5: a fitted fall of 19 %, 1.4 standard errors
    assert tr.fall > FLOOR_WITHIN / (1 + FLOOR_WITHIN) and tr.t_stat > -FLOOR_TREND_T
    assert not still_falling(wavy) and still_falling(wavy, standard_errors=0.0)


def test_floor_trend_equals_polyfit():
    """The trend and its standard error against numpy's least-squares fit with covariance."""
    rng = np.random.default_rng(3)
    rms = 1e-4 * np.exp(-0.01 * np.arange(50.0) + 0.05 * rng.standard_normal(50))
    tr = floor_trend(rms)
    assert tr.trials == 11  # k = 10 of 50 trials, and the one before them
    (slope, _), cov = np.polyfit(np.arange(11.0), np.log(rms[-11:]), 1, cov=True)
    assert tr.fall == pytest.approx(1 - np.exp(10 * slope), rel=1e-12)
    assert tr.t_stat == pytest.approx(slope / np.sqrt(cov[0, 0]), rel=1e-10)
    assert floor_trend([1.0]) is None and floor_trend([1.0, 0.0]) is None
    assert floor_trend([1.0, 2.0]).t_stat == np.inf


def test_gradient_law_on_painting_real_is_still_falling():
    """The audit's case: painting_real with the gradient law (its safe fixed step) falls by
    about 0.6 % a trial, under noise, through trial 80: no floor is claimed, and the last trial
    is below the median of the last 16."""
    spec = load_problem(problems_dir() / "painting_real.toml")
    spec = dataclasses.replace(spec, ilc=dataclasses.replace(spec.ilc, law="gradient"))
    res = simulate(spec, progress=False)
    assert np.any(np.diff(res.rms_rad[-17:]) > 0)  # not a fall at each trial
    assert not res.floor_reached and res.rms_rad[-1] < res.error_floor_rad
    assert "error floor not reached (still falling: the RMS error fell" in res.summary()
