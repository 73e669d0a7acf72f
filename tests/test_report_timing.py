"""The timings note of report.md says what the rows add up to against the total, truly."""

from __future__ import annotations

from types import SimpleNamespace

from rcopt.report import _timing_note


def _note(timings, background, report_s=0.45):
    (text,) = _timing_note(SimpleNamespace(timings_s=timings, background_stages=background),
                           report_s)
    return text


def test_painting_rows_add_up_to_less_than_the_total():
    # a painting design (a new-user trial): the figures drawn while the certificate ran in the
    # background are in no row, so 13.53 s of rows against a 17.95 s total
    t = {"model": 0.5, "references": 3.0, "simulation": 6.0, "stability": 3.0,
         "codegen": 0.58, "total": 17.5}
    text = _note(t, ("stability",))
    assert "add up to 13.53 s, less than the total of 17.95 s" in text
    assert "more than" not in text and "draws the figures while it runs, in no row" in text


def test_ur5_rows_add_up_to_more_than_the_total():
    # the UR5: the background stability stage is long and overlaps the others
    t = {"model": 1.0, "references": 40.0, "simulation": 35.0, "stability": 60.0,
         "codegen": 32.95, "total": 165.05}
    text = _note(t, ("stability",))
    assert "add up to 169.40 s, more than the total of 165.50 s" in text


def test_without_a_background_stage_the_rows_add_up_to_less():
    t = {"model": 0.5, "references": 3.0, "simulation": 6.0, "stability": 3.0, "total": 13.0}
    text = _note(t, ())
    assert "add up to 12.95 s, less than the total of 13.45 s" in text
    assert "time between the stages" in text and "background" not in text
