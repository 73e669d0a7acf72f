"""No error floor is claimed while the learning's RMS error is still falling."""

from __future__ import annotations

import numpy as np
import pytest

from rcopt.problem import load_problem, problems_dir
from rcopt.simulation import error_floor, simulate, still_falling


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
