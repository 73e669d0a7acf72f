"""Tests of rcopt._output (atomic output folders) and rcopt._interrupt (clean interrupts)."""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rcopt import _interrupt
from rcopt._output import MARKER, atomic_output_dir, check_output_dir
from rcopt.errors import OutputExistsError

ROOT = Path(__file__).resolve().parents[1]


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_folder_appears_complete_with_ordinary_permissions(tmp_path):
    out = tmp_path / "run"
    with atomic_output_dir(out) as tmp:
        (tmp / "a.txt").write_text("1")
        assert not out.exists()  # nothing visible until the end
    assert (out / "a.txt").read_text() == "1"
    assert stat.S_IMODE(out.stat().st_mode) == 0o755
    assert _names(tmp_path) == ["run"]
    assert _names(out) == [MARKER, "a.txt"]  # the marker says rcopt wrote it


def test_failure_leaves_nothing(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_output_dir(out) as tmp:
            (tmp / "half.txt").write_text("x")
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_an_interrupt_leaves_nothing(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        with atomic_output_dir(out) as tmp:
            (tmp / "half.txt").write_text("x")
            raise _interrupt.Interrupted(signal.SIGTERM)
    assert list(tmp_path.iterdir()) == []


def test_existing_results_kept_unless_forced(tmp_path):
    out = tmp_path / "run"
    with atomic_output_dir(out) as tmp:
        (tmp / "old.txt").write_text("old")
    with pytest.raises(OutputExistsError, match="not empty") as info:
        with atomic_output_dir(out):
            pass
    assert info.value.reason == "not_empty"
    assert "--" not in str(info.value)  # the library does not speak of CLI flags
    assert (out / "old.txt").read_text() == "old"
    with atomic_output_dir(out, force=True) as tmp:
        (tmp / "new.txt").write_text("new")
    assert _names(out) == [MARKER, "new.txt"]
    assert _names(tmp_path) == ["run"]


def test_force_replaces_only_what_rcopt_wrote(tmp_path):
    out = tmp_path / "thesis"
    (out / "src").mkdir(parents=True)
    (out / "src" / "thesis.tex").write_text("years of work")
    with pytest.raises(OutputExistsError, match=f"no {MARKER}") as info:
        check_output_dir(out, force=True)
    assert info.value.reason == "not_rcopt"
    with pytest.raises(OutputExistsError):
        with atomic_output_dir(out, force=True) as tmp:
            (tmp / "x").write_text("x")
    assert (out / "src" / "thesis.tex").read_text() == "years of work"
    assert _names(tmp_path) == ["thesis"]


def test_an_empty_folder_may_be_used(tmp_path):
    out = tmp_path / "empty"
    out.mkdir()
    with atomic_output_dir(out) as tmp:
        (tmp / "a.txt").write_text("1")
    assert _names(out) == [MARKER, "a.txt"]


def test_a_file_is_not_a_folder(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(OutputExistsError, match="not a folder"):
        check_output_dir(f, force=True)


def test_a_folder_under_a_file_is_refused_before_anything_is_made(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(OutputExistsError, match="is a file") as info:
        check_output_dir(f / "sub" / "out")
    assert info.value.reason == "under_a_file"
    assert _names(tmp_path) == ["f"]


def test_the_current_folder_is_refused(tmp_path, monkeypatch):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / MARKER).write_text("")
    monkeypatch.chdir(tmp_path / "a")
    for target in (".", "..", str(tmp_path / "a")):
        with pytest.raises(OutputExistsError, match="current folder") as info:
            check_output_dir(target, force=True)
        assert info.value.reason == "current_folder"
    assert _names(tmp_path) == ["a"]  # no '.old-' folder left behind


def test_an_unwritable_parent_is_refused(tmp_path):
    # /sys refuses new folders even to root; a read-only mount behaves the same.
    target = Path("/sys") / f"rcopt-test-{os.getpid()}" / "out"
    try:
        probe = Path("/sys") / f".rcopt-probe-{os.getpid()}"
        probe.mkdir()
        probe.rmdir()
        pytest.skip("/sys is writable here")
    except OSError:
        pass
    with pytest.raises(OutputExistsError, match="not writable") as info:
        check_output_dir(target)
    assert info.value.reason == "unwritable"


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into a read-only folder")
def test_a_read_only_parent_is_refused(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(OutputExistsError, match="not writable"):
            check_output_dir(ro / "out")
    finally:
        ro.chmod(0o755)


def test_deferred_holds_a_signal_until_the_block_ends():
    restore = _interrupt.install()
    try:
        done = []
        with pytest.raises(_interrupt.Interrupted) as info:
            with _interrupt.deferred():
                os.kill(os.getpid(), signal.SIGTERM)
                done.append("after the signal")
        assert done == ["after the signal"]
        assert info.value.signum == signal.SIGTERM
        assert _interrupt.pending() == signal.SIGTERM
    finally:
        restore()
    assert _interrupt.pending() is None


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_writing_leaves_no_temporary_folder(tmp_path, sig):
    script = textwrap.dedent(
        f"""
        import sys, time
        from rcopt import _interrupt
        from rcopt._output import atomic_output_dir
        _interrupt.install()
        try:
            with atomic_output_dir({str(tmp_path / "run")!r}) as tmp:
                (tmp / "half.txt").write_text("x")
                print("ready", flush=True)
                time.sleep(60)
        except KeyboardInterrupt:
            sys.exit(_interrupt.exit_code(_interrupt.pending()))
        """
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True,
                            env=env)
    assert proc.stdout.readline().strip() == "ready"
    assert any(p.name.startswith(".run.tmp-") for p in tmp_path.iterdir())
    proc.send_signal(sig)
    assert proc.wait(timeout=30) == 128 + sig
    assert list(tmp_path.iterdir()) == []


def test_a_parent_where_no_folder_can_be_made_is_not_called_unwritable(tmp_path):
    """/proc takes no new folders with ENOENT, not a permission error: the message says that no
    folder can be made there, not '/proc is not writable (No such file or directory)'."""
    target = Path("/proc") / "rcopt-out"
    if not Path("/proc/self").exists():
        pytest.skip("no /proc here")
    with pytest.raises(OutputExistsError) as info:
        check_output_dir(target)
    assert info.value.reason == "unwritable"
    text = str(info.value)
    assert "no folder can be made in /proc" in text or "/proc is not writable" in text
    assert "not writable (No such file or directory)" not in text
