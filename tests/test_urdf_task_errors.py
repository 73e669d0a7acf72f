"""A URDF task's [robot] mistakes are reported under the key that is wrong."""

from __future__ import annotations

import pytest

from rcopt.errors import ProblemFileError
from rcopt.problem import load_problem, problems_dir

SHIPPED = problems_dir() / "ur5_painting.toml"


def _ur5(tmp_path, old: str, new: str):
    text = SHIPPED.read_text()
    assert old in text
    urdf = (problems_dir() / "robots" / "ur5.urdf").as_posix()
    text = text.replace('urdf = "robots/ur5.urdf"', f'urdf = "{urdf}"').replace(old, new)
    path = tmp_path / "ur5_task.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "old, new, start, words",
    [
        ('tip_link = "tool0"', 'tip_link = "tool9"',
         "[robot].tip_link = 'tool9'; expected a link of",
         ["'tool0'", "'wrist_3_link'", "(the nearest by spelling: 'tool0')"]),
        ('base_link = "base_link"', 'base_link = "base9"',
         "[robot].base_link = 'base9'; expected a link of", ["'base_link'", "'tool0'"]),
        ('base_link = "base_link"\ntip_link = "tool0"',
         'base_link = "wrist_1_link"\ntip_link = "shoulder_link"',
         "[robot].tip_link = 'shoulder_link'; expected a link below base_link = 'wrist_1_link'",
         ["'wrist_2_link'", "'tool0'"]),
    ],
)
def test_a_wrong_link_names_its_key_and_the_links_there_are(tmp_path, old, new, start, words):
    path = _ur5(tmp_path, old, new)
    with pytest.raises(ProblemFileError) as info:
        load_problem(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: {start}"), msg
    assert "[robot].urdf" not in msg
    for w in words:
        assert w in msg


def test_a_copied_task_says_how_to_find_its_urdf(tmp_path):
    """`rcopt tasks` says: copy one to make your own; a URDF task's URDF path is relative to
    the file's folder, so the message says where the shipped URDF is and how to use it."""
    path = tmp_path / "mine.toml"
    path.write_text(SHIPPED.read_text())
    with pytest.raises(ProblemFileError) as info:
        load_problem(path)
    msg = str(info.value)
    shipped = (problems_dir() / "robots" / "ur5.urdf").as_posix()
    assert msg.startswith(f"{path}: [robot].urdf = 'robots/ur5.urdf'; expected a URDF file")
    assert f'give its absolute path: urdf = "{shipped}"' in msg
    # with that line the copy loads
    path.write_text(SHIPPED.read_text().replace('"robots/ur5.urdf"', f'"{shipped}"'))
    assert load_problem(path).robot.is_urdf
    other = tmp_path / "other.toml"
    other.write_text(SHIPPED.read_text().replace("robots/ur5.urdf", "robots/ur7.urdf"))
    with pytest.raises(ProblemFileError, match="give an absolute path, or copy the URDF beside"):
        load_problem(other)
