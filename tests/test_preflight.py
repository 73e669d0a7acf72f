"""rcopt.preflight: what `rcopt design` would refuse is known by `rcopt check`."""

from __future__ import annotations

import pytest

from rcopt.cli import main
from rcopt.errors import InputError
from rcopt.preflight import preflight, preflight_problems
from rcopt.problem import load_problem, problems_dir


def _painting(tmp_path, old: str, new: str):
    text = (problems_dir() / "painting.toml").read_text()
    assert old in text
    path = tmp_path / "painting.toml"
    path.write_text(text.replace(old, new))
    return path


def test_impossible_velocity_limit_is_refused_by_check(tmp_path, capsys):
    """A joint must move more between two fixed instants than its velocity limit allows."""
    path = _painting(tmp_path, "velocity_rad_s = [3.0, 3.0]", "velocity_rad_s = [0.5, 0.5]")
    spec = load_problem(path)
    problems = preflight_problems(spec)
    assert len(problems) == 1 and problems[0].is_error
    assert problems[0].commands == ("design",)
    msg = problems[0].message
    assert "[design.limits].velocity_rad_s = [0.5, 0.5]" in msg and str(path) in msg
    assert "expected a limit of at least" in msg
    with pytest.raises(InputError, match=r"velocity_rad_s = \[0\.5, 0\.5\]"):
        preflight(spec, "design")
    preflight(spec, "simulate")  # the quick reference has no limits to meet
    assert main(["check", "--task", str(path)]) == 2
    assert "velocity_rad_s = [0.5, 0.5]" in capsys.readouterr().err


def test_impossible_acceleration_limit_is_refused_by_check(tmp_path):
    path = _painting(tmp_path, "acceleration_rad_s2 = [20.0, 20.0]",
                     "acceleration_rad_s2 = [0.05, 0.05]")
    with pytest.raises(InputError, match=r"acceleration_rad_s2 = \[0\.05, 0\.05\].*from"):
        preflight(load_problem(path), "design")
