"""The docs' Python examples run from any folder: a problem file is found with problems_dir(),
not by a path relative to the source root (a new-user trial ran them from another folder)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
FENCE = re.compile(r"^```python\n(.*?)^```", re.S | re.M)
RELATIVE = re.compile(r"""["'](?:\./)?rcopt/problems/""")


def _python_blocks(path: Path) -> list[str]:
    return FENCE.findall(path.read_text())


def test_no_python_example_reads_a_problem_by_a_source_relative_path():
    bad = [f"{p.name}: {m.group(0)}" for p in DOCS for b in _python_blocks(p)
           for m in RELATIVE.finditer(b)]
    assert not bad, bad


@pytest.mark.slow
def test_plant_certificate_example_runs_from_another_folder(tmp_path):
    (body,) = _python_blocks(ROOT / "docs" / "plant-certificate.md")[:1]
    done = subprocess.run([sys.executable, "-P", "-c", body], cwd=tmp_path,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "monotone" in done.stdout
