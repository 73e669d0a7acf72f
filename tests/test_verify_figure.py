"""The verification folder's figure and the process that draws it (rcopt._verify_figure).

Oracle: the same function drawn in this process (the file must be the same bytes whichever
process drew it), and the fall-back when the process is not there."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import PAINTING

from rcopt import _verify_figure as vf
from rcopt import certificate as cert
from rcopt.problem import load_problem

PNG = b"\x89PNG\r\n\x1a\n"


def _curves():
    w = np.fft.rfftfreq(2000, 1e-3)[1:] * 2 * np.pi
    rng = np.random.default_rng(3)
    return w, np.vstack([w / (10 + w), w / (12 + w)]) + 1e-3 * rng.random((2, w.size))


@pytest.fixture(autouse=True)
def _always_start(monkeypatch):
    """The process is started whatever the machine's load (the tests check it, not when)."""
    monkeypatch.setenv(vf.FIGURE_PROCESS_ENV, "1")


@pytest.mark.parametrize("cutoff", [None, 20.0])
def test_process_draws_the_same_png_as_this_process(cutoff):
    w, c = _curves()
    here = vf.draw_ilc_condition(w, c, Delta_s=1e-3, q_filter_cutoff_hz=cutoff)
    worker = vf.start_figure_worker()
    assert worker is not None
    worker.submit(w, c, Delta_s=1e-3, q_filter_cutoff_hz=cutoff)
    there = worker.result()
    worker.close()
    assert here.startswith(PNG) and there == here


def test_not_analysed_figure_and_an_unused_process_ends():
    png = vf.draw_ilc_condition(np.zeros(0), np.zeros((2, 0)), Delta_s=1e-3,
                                q_filter_cutoff_hz=None, analysed=False)
    assert png.startswith(PNG)
    worker = vf.start_figure_worker()
    assert worker is not None and worker.result() is None  # nothing submitted
    worker.close()
    assert worker._proc.returncode is not None


def test_a_failed_process_gives_none_and_the_certificate_draws_it_here(monkeypatch):
    """A process that died (or was never there) leaves the figure to certify_problem, which
    draws the same figure itself; the report's numbers do not depend on where it was drawn."""
    worker = vf.start_figure_worker()
    assert worker is not None
    worker._proc.kill()
    worker._proc.wait()
    w, c = _curves()
    worker.submit(w, c, Delta_s=1e-3, q_filter_cutoff_hz=None)
    assert worker.result() is None
    monkeypatch.setenv(vf.FIGURE_PROCESS_ENV, "0")
    assert vf.start_figure_worker() is None

    monkeypatch.setenv(vf.FIGURE_PROCESS_ENV, "1")
    spec = load_problem(PAINTING)
    worker = vf.start_figure_worker()
    report = cert.certify_problem(spec, scope="nominal", figure=worker)
    assert worker._proc.returncode == 0  # used and ended by certify_problem
    assert report.figure is not None and report.figure[0] is report.ilc
    assert report.figure[1] == cert.plot_ilc_condition(report.ilc)
    worker = vf.start_figure_worker()
    worker._proc.kill()
    here = cert.certify_problem(spec, scope="nominal", figure=worker)
    assert here.figure[1] == report.figure[1]
    assert here.gain_full.gamma == report.gain_full.gamma
    np.testing.assert_array_equal(here.decay.P, report.decay.P)


def test_the_process_is_started_only_when_a_core_is_free(monkeypatch):
    monkeypatch.delenv(vf.FIGURE_PROCESS_ENV)
    free = vf._a_core_is_free
    monkeypatch.setattr(vf, "_a_core_is_free", lambda: False)
    assert vf.start_figure_worker() is None
    monkeypatch.setattr(vf, "_a_core_is_free", lambda: True)
    worker = vf.start_figure_worker()
    assert worker is not None
    worker.close()
    monkeypatch.setattr(vf.os, "cpu_count", lambda: 1)
    assert free() is False
