"""Tests of rcopt.problem and the `rcopt check` / `rcopt tasks` commands."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from rcopt import cli
from rcopt.errors import ProblemFileError
from rcopt.problem import (
    field_table,
    list_problems,
    load_problem,
    problems_dir,
    resolve_task,
    section_classes,
)

ROOT = Path(__file__).resolve().parents[1]
PAINTING = ROOT / "rcopt" / "problems" / "painting.toml"


def _variant(tmp_path: Path, old: str, new: str, *, count: int = 1) -> Path:
    text = PAINTING.read_text()
    assert old in text, old
    path = tmp_path / "variant.toml"
    path.write_text(text.replace(old, new, count))
    return path


def _run_check(path: Path, capsys) -> tuple[int, str, str]:
    code = cli.main(["check", "--task", str(path)])
    out, err = capsys.readouterr()
    return code, out, err


def test_painting_loads_with_table1_and_table3_values():
    spec = load_problem(PAINTING)
    assert spec.robot.masses == (5.0, 3.0)
    assert spec.robot.lengths == (1.0, 1.0)
    assert spec.robot.inertias == (2.0, 5.0)
    fr = spec.plant.friction
    assert fr is not None
    assert fr.breakaway_torque == (30e-3, 10e-4)
    assert fr.coulomb_torque == (24e-3, 5e-4)
    assert fr.viscous_coefficient == (0.001, 0.001)
    assert fr.breakaway_velocity == (0.01, 0.01)
    assert spec.path is not None and spec.path.parts == (2, 10)
    assert spec.duration_s == pytest.approx(6.0)
    true = spec.plant.parameters(spec.robot)
    assert true.masses != spec.robot.masses  # the plant differs from the model


def test_every_shipped_problem_is_valid():
    names = [name for name, _ in list_problems()]
    assert "painting" in names
    for _, path in list_problems():
        load_problem(path)
    load_problem(ROOT / "benchmarks" / "ilc_reference.toml")


def test_path_waypoints_are_reachable():
    from rcopt.dynamics import planar_arm
    from rcopt.trajectory import ik_two_link

    for _, path in list_problems():
        spec = load_problem(path)
        if spec.path is not None and not spec.robot.is_urdf:  # URDF paths: tests/test_ur5_task.py
            w = np.asarray(spec.path.waypoints)
            q = ik_two_link(w, *spec.robot.lengths, elbow=spec.path.elbow)
            arm = planar_arm(masses=[1.0, 1.0], lengths=list(spec.robot.lengths))
            np.testing.assert_allclose(np.asarray(arm.tip.map(len(q))(q.T)).T, w, atol=1e-12)


def test_check_prints_summary(capsys):
    code, out, err = _run_check(PAINTING, capsys)
    assert code == 0, err
    assert "valid" in out
    for word in ("robot", "plant", "observer", "ilc", "Stribeck", "6001 samples"):
        assert word in out


def test_check_prints_uncertainty_ranges(tmp_path, capsys):
    code, out, _ = _run_check(PAINTING, capsys)
    assert "uncertainty" not in out  # painting has no [uncertainty]
    path = tmp_path / "set.toml"
    path.write_text(PAINTING.read_text() + "\n[uncertainty]\nmass_scale_min = [0.9, 0.95]\n"
                    "mass_scale_max = [1.1, 1.2]\npayload_max_kg = 0.4\n")
    code, out, err = _run_check(path, capsys)
    assert code == 0, err
    lines = [ln for ln in out.splitlines() if "mass_scale" in ln or "payload" in ln]
    assert lines[0].startswith("uncertainty uniform sampling, seed 0; mass_scale [0.9, 0.95]")
    assert "to [1.1, 1.2]" in lines[0]
    assert lines[1].split() == ["payload", "0", "to", "0.4", "kg"]
    assert "inertia_scale" not in out  # left at the model's own value


def test_tasks_lists_problem_files(capsys):
    assert cli.main(["tasks"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^painting\s+Spray painting", out, re.M)


def test_resolve_task_by_name_and_path():
    assert resolve_task("painting") == problems_dir() / "painting.toml"
    assert resolve_task(str(PAINTING)) == PAINTING
    with pytest.raises(ProblemFileError, match="no shipped problem file") as info:
        resolve_task("no_such_task")
    message = str(info.value)
    assert "painting" in message and "path to a TOML problem file" in message
    assert "--" not in message  # the library does not speak of CLI flags; the CLI adds them


def test_problem_files_are_package_data():
    """Found with importlib.resources inside the package, so a plain install has them."""
    from importlib import resources

    assert problems_dir() == Path(str(resources.files("rcopt") / "problems"))
    assert problems_dir().parent == ROOT / "rcopt"
    assert {name for name, _ in list_problems()} >= {"painting", "welding", "palletizing"}


def test_unknown_task_on_the_command_line_names_the_flag(capsys):
    assert cli.main(["check", "--task", "paintin"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith("rcopt check: error: --task 'paintin': no shipped problem file")
    assert "./paintin.toml" in err


def test_doctests():
    import doctest

    from rcopt import problem

    result = doctest.testmod(problem, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 4 and result.failed == 0


@pytest.mark.parametrize(
    "old, new, fragments",
    [
        # not TOML at all
        ("[robot]\n", "[robot\n", ["not valid TOML"]),
        # a wrong type
        ("masses = [5.0, 3.0]", 'masses = "heavy"', ["[robot].masses", "'heavy'", "expected"]),
        # a negative mass
        ("masses = [5.0, 3.0]", "masses = [5.0, -3.0]", ["[robot].masses", "-3.0", "positive"]),
        # an unknown key (a typo)
        ("Kd = [20.0, 20.0]", "Kdd = [20.0, 20.0]", ["[controller].Kdd", "unknown key", "Kd"]),
        # a wrong length
        ("Kp = [100.0, 100.0]", "Kp = [100.0]", ["[controller].Kp", "2 positive numbers"]),
        # a bad choice
        ('form = "A"', 'form = "C"', ["[observer].form", "'C'", "'A', 'B'"]),
        # out of range
        ("Delta_s = 0.001", "Delta_s = -0.01", ["[ilc].Delta_s", "-0.01", ">= 0"]),
        # an unknown section
        ("[simulation]", "[simulations]", ["[simulations]", "unknown section"]),
        # cross-key check: part indices
        ("parts = [2, 10]", "parts = [2, 12]", ["[path].parts", "[2, 12]"]),
        # the time shift is not a whole number of samples
        ("Delta_s = 0.001", "Delta_s = 0.0015", ["[ilc].Delta_s", "0.0015", "whole number"]),
        # the step does not divide the trial
        (
            "sample_time_s = 0.001",
            "sample_time_s = 0.0007",
            ["[simulation].sample_time_s", "whole"],
        ),
        # a plant link without inertia about its joint
        (
            "[plant]\nmasses = [5.0, 3.3]",
            "[plant]\nmasses = [5.0, 3.3]\ncom = [0.0, 1.0]\ninertias = [0.0, 5.0]",
            ["[plant].com", "link 1"],
        ),
        # breakaway below Coulomb
        (
            "breakaway_torque = [30e-3, 10e-4]",
            "breakaway_torque = [1e-3, 10e-4]",
            ["[plant.friction].breakaway_torque", "coulomb"],
        ),
    ],
)
def test_bad_files_give_exit_2_and_one_line(tmp_path, capsys, old, new, fragments):
    path = _variant(tmp_path, old, new)
    code, out, err = _run_check(path, capsys)
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert str(path) in lines[0]
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])


@pytest.mark.parametrize(
    "old, new, ending",
    [
        ("masses = [5.0, 3.0]", 'masses = [5.0, "heavy"]',
         "[robot].masses[1] = 'heavy'; expected a positive number in kg."),
        ("Kp = [100.0, 100.0]", 'Kp = [100.0, "stiff"]',
         "[controller].Kp[1] = 'stiff'; expected a positive number in 1/s^2 (one per joint)."),
        ("[0.6, 1.0], [1.0, 1.0]", '[0.6, 1.0], [1.0, "up"]',
         "[path].waypoints[3] = [1.0, 'up']; expected an [x, y] pair of numbers in m (the tool "
         "tip of a planar arm)."),
        ("[0.6, 1.0], [1.0, 1.0]", "[0.6, 1.0], [1.0, 1.0, 0.0]",
         "[path].waypoints[3] = [1.0, 1.0, 0.0]; expected an [x, y] pair of numbers in m (the "
         "tool tip of a planar arm)."),
        ("parts = [2, 10]", 'parts = [2, "ten"]',
         "[path].parts[1] = 'ten'; expected a whole number >= 0."),
        ('"improved", "quintic"', '"improvd", "quintic"',
         "[trajectory].methods[1] = 'improvd'; expected one of 'cubic', 'improved', "
         "'quintic', 'rational' (did you mean improved?)."),
    ],
)
def test_a_bad_list_entry_names_file_key_index_and_value(tmp_path, capsys, old, new, ending):
    """One line: the file, key[index] (0-based, as TOML arrays and the files' comments count),
    the entry and what one entry must be; not the entry alone, nor the whole list."""
    path = _variant(tmp_path, old, new)
    code, out, err = _run_check(path, capsys)
    assert code == 2 and out == ""
    (line,) = err.strip().splitlines()
    assert line == f"rcopt check: error: {path}: {ending}"


def test_a_bad_joint_path_row_names_its_index(tmp_path):
    """[joint_path].waypoints_rad: the row, by index (a non-finite number is refused too)."""
    text = PAINTING.read_text()
    start, end = text.index("[path]"), text.index("[trajectory]")
    joint = ("[joint_path]\nwaypoints_rad = [[0.0, 0.5], [0.4, nan], [0.0, 0.5]]\n"
             "segment_durations_s = [0.5, 0.5]\n\n")
    path = tmp_path / "joint.toml"
    path.write_text(text[:start] + joint + text[end:])
    with pytest.raises(ProblemFileError) as err:
        load_problem(path)
    assert str(err.value) == (f"{path}: [joint_path].waypoints_rad[1] = [0.4, nan]; expected a "
                              "row of 2 numbers in rad (one per joint).")


def test_missing_section_is_an_error(tmp_path, capsys):
    text = PAINTING.read_text()
    start = text.index("[controller]")
    end = text.index("# Observer A")
    path = tmp_path / "no_controller.toml"
    path.write_text(text[:start] + text[end:])
    code, _, err = _run_check(path, capsys)
    assert code == 2
    assert "[controller] is missing; expected a [controller] section" in err and str(path) in err


def test_missing_key_is_an_error(tmp_path):
    path = _variant(tmp_path, "Kd = [20.0, 20.0]       # 1/s\n", "")
    with pytest.raises(ProblemFileError, match=r"\[controller\]\.Kd is missing"):
        load_problem(path)


@pytest.mark.parametrize("line, message", [
    ("Kp = [100.0, 100.0]     # 1/s^2\n",
     "[controller].Kp is missing; expected this key (position gain of e'' + Kd e' + Kp e = 0, "
     "in 1/s^2; docs/problem-format.md)."),
    ('name = "painting"\n',
     "[task].name is missing; expected this key (short name of the task, used in output folder "
     "names; docs/problem-format.md)."),  # no unit: not "(-)"
])
def test_a_missing_key_says_what_it_is_and_its_unit(tmp_path, line, message):
    path = _variant(tmp_path, line, "")
    with pytest.raises(ProblemFileError) as err:
        load_problem(path)
    assert str(err.value) == f"{path}: {message}"


def test_missing_file_and_debug_traceback(tmp_path, capsys):
    missing = tmp_path / "absent.toml"
    code, _, err = _run_check(missing, capsys)
    assert code == 2 and "no such file" in err
    with pytest.raises(ProblemFileError):
        cli.main(["--debug", "check", "--task", str(missing)])


def test_observer_off_needs_no_gain_but_on_does(tmp_path):
    off = load_problem(_variant(tmp_path, 'form = "A"\ngain = [40.0, 40.0]', "enabled = false"))
    assert off.observer.gain == (0.0, 0.0) and not off.observer.enabled
    with pytest.raises(ProblemFileError, match=r"\[observer\]\.gain is missing"):
        load_problem(_variant(tmp_path, "gain = [40.0, 40.0]", ""))


def test_scalar_broadcasts_to_all_joints(tmp_path):
    spec = load_problem(_variant(tmp_path, "Kp = [100.0, 100.0]", "Kp = 50"))
    assert spec.controller.Kp == (50.0, 50.0)


def test_exactly_one_of_path_and_joint_path(tmp_path):
    extra = "\n[joint_path]\nwaypoints_rad = [[0, 0], [1, 1]]\nsegment_durations_s = [1.0]\n"
    path = tmp_path / "both.toml"
    path.write_text(PAINTING.read_text() + extra)
    with pytest.raises(ProblemFileError, match="exactly one"):
        load_problem(path)


def test_spec_is_frozen():
    spec = load_problem(PAINTING)
    with pytest.raises(AttributeError):
        spec.robot.masses = (1.0, 1.0)  # type: ignore[misc]


def test_problem_format_doc_documents_every_key():
    doc = (ROOT / "docs" / "problem-format.md").read_text()
    for section, cls in section_classes().items():
        assert f"[{section}]" in doc, section
        for key, unit, _meaning, _default in field_table(cls):
            assert re.search(rf"`{re.escape(key)}`", doc), (section, key)
            assert unit in doc, (section, key, unit)


def test_help_and_module_entry_point():
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "rcopt", "--help"], capture_output=True, text=True, check=True
    ).stdout
    assert "check" in out and "tasks" in out


@pytest.mark.parametrize(
    "old, new, ending",
    [
        # the example of docs/problem-format.md, word for word
        (
            "Delta_s = 0.001",
            "Delta_s = -0.01",
            "[ilc].Delta_s = -0.01; expected a number >= 0 in s.",
        ),
        (
            "sample_time_s = 0.001",
            "sample_time_s = 0.0",
            "[simulation].sample_time_s = 0.0; expected a positive number in s.",
        ),
        (
            "durations_s = [1.0, 4.0, 1.0]",
            "durations_s = [1.0, -4.0, 1.0]",
            "[path].durations_s[1] = -4.0; expected a positive number in s.",
        ),
        (
            "Kd = [20.0, 20.0]",
            "Kd = [20.0, -1.0]",
            "[controller].Kd[1] = -1.0; expected a positive number in 1/s (one per joint).",
        ),
    ],
)
def test_sign_is_said_once(tmp_path, capsys, old, new, ending):
    """The expected range is stated once ("positive number in s", not "... in s > 0")."""
    code, _, err = _run_check(_variant(tmp_path, old, new), capsys)
    assert code == 2
    assert err.strip().endswith(ending), err


def test_unknown_key_and_section_suggest_the_closest_name(tmp_path, capsys):
    code, _, err = _run_check(_variant(tmp_path, "Kd = [20.0, 20.0]", "Kdd = [20.0, 20.0]"), capsys)
    assert code == 2 and "did you mean Kd?" in err and "[controller].Kdd = [20.0, 20.0]" in err
    code, _, err = _run_check(_variant(tmp_path, "[simulation]", "[simulations]"), capsys)
    assert code == 2 and err.count("\n") == 1
    assert "[simulations] is an unknown section" in err and "did you mean [simulation]?" in err
    assert "'...'" not in err  # a table has no value to show
    code, _, err = _run_check(_variant(tmp_path, "[plant]", "[nonsense_words]"), capsys)
    assert code == 2 and "did you mean" not in err and "expected one of [task]" in err


def test_feedback_gains_rk4_cannot_integrate_are_refused_at_load(tmp_path):
    from rcopt.problem import rk4_amplification, rk4_real_axis_limit

    # RK4's amplification is 1 exactly at its real-axis limit (two independent computations)
    x = rk4_real_axis_limit()
    assert float(rk4_amplification(-x)) == pytest.approx(1.0, abs=1e-12)
    # under-damped: poles -10 +- 31623j at h = 1 ms, |lambda h| = 31.6
    with pytest.raises(ProblemFileError, match=r"\[controller\]\.Kp = \[1e\+?0?9|RK4") as err:
        load_problem(_variant(tmp_path, "Kp = [100.0, 100.0]", "Kp = [1e9, 1e9]"))
    assert "joint 1" in str(err.value) and "sample_time_s = 0.001 s" in str(err.value)
    # over-damped: the fast real pole -Kd + ... = -4999.98 1/s, lambda h = -5.0 < -2.785
    with pytest.raises(ProblemFileError, match="RK4 integrates stably") as err:
        load_problem(_variant(tmp_path, "Kd = [20.0, 20.0]", "Kd = [20.0, 5000.0]"))
    assert "[controller].Kd = [20.0, 5000.0]" in str(err.value) and "joint 2" in str(err.value)
    # just inside the real-axis limit: accepted (pole -Kd + Kp/Kd ~ -2700 1/s, lambda h = -2.7)
    spec = load_problem(_variant(tmp_path, "Kd = [20.0, 20.0]", "Kd = [20.0, 2700.0]"))
    assert spec.controller.Kd == (20.0, 2700.0)


def test_a_urdf_path_that_is_a_folder_says_so(tmp_path):
    ur5 = ROOT / "rcopt" / "problems" / "ur5_painting.toml"
    (tmp_path / "robots").mkdir()
    path = tmp_path / "ur5_dir.toml"
    path.write_text(ur5.read_text().replace('urdf = "robots/ur5.urdf"', 'urdf = "robots"'))
    with pytest.raises(ProblemFileError, match=r"\[robot\]\.urdf = 'robots'.*robots is a folder"):
        load_problem(path)
    path.write_text(ur5.read_text().replace('urdf = "robots/ur5.urdf"', 'urdf = "robots/no.urdf"'))
    with pytest.raises(ProblemFileError, match=r"no file .*robots/no\.urdf"):
        load_problem(path)


def test_a_shipped_file_name_typed_as_a_path_points_to_the_task(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["check", "--task", "painting.toml"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "'painting.toml': no such file in the current folder" in err
    assert f"'painting' is {problems_dir() / 'painting.toml'}" in err
    assert cli.main(["check", "--task", "paintin"]) == 2
    assert "did you mean painting?" in capsys.readouterr().err
    (tmp_path / "painting.toml").write_text(PAINTING.read_text())  # a file here is used
    assert resolve_task("painting.toml") == Path("painting.toml")


@pytest.mark.parametrize(
    "value, kw, message",
    [
        ([0.5, "x"], {}, "q[1] = 'x'; expected a real number (an entry of a vector)."),
        ([0.5, -2.0], {"positive": True}, "q[1] = -2.0; expected every entry > 0."),
        ([0.5, float("inf")], {}, "q[1] = inf; expected finite numbers (no NaN or inf)."),
        ([0.0, -1.0], {"nonnegative": True}, "q[1] = -1.0; expected every entry >= 0."),
        ("ab", {}, "q = 'ab'; expected a vector of real numbers."),
    ],
)
def test_check_vector_names_the_entry_it_refuses(value, kw, message):
    """The library's validator (rcopt._validation) names a bad entry by index, as the
    problem-file parser does."""
    from rcopt._validation import check_vector
    from rcopt.errors import InputError

    with pytest.raises(InputError) as err:
        check_vector("q", value, **kw)
    assert str(err.value) == message


@pytest.mark.parametrize("written, shown", [("true", "true"), ("[true, 9.81]", "[true, 9.81]")])
def test_a_boolean_in_an_error_is_spelt_as_toml_spells_it(tmp_path, written, shown):
    """'[robot].gravity = true' in the message, not Python's 'True' (new-user trial)."""
    path = tmp_path / "bool.toml"
    path.write_text(PAINTING.read_text().replace("gravity = 9.81", f"gravity = {written}", 1))
    with pytest.raises(ProblemFileError) as info:
        load_problem(path)
    assert f"[robot].gravity = {shown};" in str(info.value)
    assert "True" not in str(info.value)


def test_norm_optimal_law_key_says_where_it_linearises():
    """The [ilc].law help and its row in docs/problem-format.md say what the law does by
    default (rcopt.learning.NormOptimalILC, relinearise_every = None): it linearises the model
    once, around the first trial, not around the last trial."""
    import dataclasses

    from rcopt.learning import NormOptimalILC

    defaults = {f.name: f.default for f in dataclasses.fields(NormOptimalILC)}
    assert defaults["relinearise_every"] is None  # the default the wording describes
    help_text = {key: meaning for key, _u, meaning, _d in field_table(section_classes()["ilc"])}
    doc = (ROOT / "docs" / "problem-format.md").read_text()
    row = next(line for line in doc.splitlines() if line.startswith("| `law` |"))
    for text in (help_text["law"], row):
        assert "around the first trial" in text and "last trial" not in text, text
        assert "linearised once, at the first update" in text, text
