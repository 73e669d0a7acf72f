"""Atomic output folders: checked before the work, built beside the target, renamed into place.

Every writer of results (:func:`rcopt.simulation.write_simulation`,
:func:`rcopt.stability.write_verification`, :func:`rcopt.codegen.write_package`,
:func:`rcopt.report.write_report`) uses :func:`atomic_output_dir`, so that

- a folder that cannot be written is refused by :func:`check_output_dir` before any long work
  (a path under a file, a read-only or otherwise unwritable parent, the current folder or one
  that contains it);
- an output folder is either absent or complete: the files are built in a hidden temporary
  folder beside the target and renamed into place in one step, and no temporary folder is left
  behind by an error or an interrupt (SIGINT, and SIGTERM once :mod:`rcopt._interrupt` handles
  it);
- an existing non-empty folder is replaced only with ``force``, and only if rcopt wrote it (it
  holds the marker file :data:`MARKER`); anything else is refused.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from rcopt._interrupt import deferred
from rcopt._version import __version__
from rcopt.errors import OutputExistsError

__all__ = ["MARKER", "check_output_dir", "atomic_output_dir"]

#: The file that marks a folder as written by rcopt, so that ``force`` may replace it.
MARKER = ".rcopt-output"


def _refuse(out: Path, reason: str, message: str) -> OutputExistsError:
    return OutputExistsError(f"{out}: {message}", path=out, reason=reason)


def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists():
        if p.parent == p:
            break
        p = p.parent
    return p


def check_output_dir(out_dir: str | Path, *, force: bool = False) -> Path:
    """Return ``out_dir`` as a path if it may be written, else raise :class:`OutputExistsError`.

    Call it before long work, so that a bad output folder fails at once. Nothing is left behind:
    whether the parent can be written is tested by creating and removing an empty folder in the
    nearest existing ancestor.

    Parameters
    ----------
    out_dir : str or pathlib.Path
        The output folder: new, empty, or (with ``force``) one that rcopt wrote.
    force : bool
        Allow replacing an existing non-empty folder that holds the marker :data:`MARKER`.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    OutputExistsError
        With ``reason`` (``"not_a_folder"``, ``"under_a_file"``, ``"current_folder"``,
        ``"not_empty"``, ``"not_rcopt"`` or ``"unwritable"``) and ``path`` attributes, so that a
        caller such as the command line can add its own advice.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> base = pathlib.Path(tempfile.mkdtemp())
    >>> check_output_dir(base / "new") == base / "new"
    True
    >>> _ = (base / "notes.txt").write_text("mine")
    >>> check_output_dir(base / "notes.txt" / "out")
    Traceback (most recent call last):
    ...
    rcopt.errors.OutputExistsError: ...out: ...notes.txt is a file; expected a folder path.
    """
    out = Path(out_dir)
    resolved = out.resolve()
    if out.exists() and not out.is_dir():
        raise _refuse(out, "not_a_folder", "exists and is not a folder; expected a folder path.")
    for parent in resolved.parents:
        if parent.exists() and not parent.is_dir():
            raise _refuse(out, "under_a_file", f"{parent} is a file; expected a folder path.")
    cwd = Path.cwd().resolve()
    if out.exists() and (resolved == cwd or resolved in cwd.parents):
        raise _refuse(
            out,
            "current_folder",
            "is the current folder or contains it, which cannot be replaced; expected a new "
            "folder (or run from elsewhere).",
        )
    if resolved.parent == resolved:
        raise _refuse(out, "current_folder", "is a file-system root; expected a new folder.")
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise _refuse(
                out,
                "not_empty",
                "folder exists and is not empty; expected a new or empty folder.",
            )
        if not (out / MARKER).is_file():
            raise _refuse(
                out,
                "not_rcopt",
                f"folder exists, is not empty and was not written by rcopt (it has no {MARKER} "
                "file), so it is not replaced; expected a new or empty folder, or one that "
                "rcopt wrote.",
            )
    base = _nearest_existing(resolved.parent)
    try:
        with deferred():
            os.rmdir(tempfile.mkdtemp(prefix=".rcopt-probe-", dir=base))
    except OSError as err:
        raise _refuse(
            out,
            "unwritable",
            (f"cannot be created: {base} is not writable ({err.strerror})"
             if err.errno in (errno.EACCES, errno.EPERM, errno.EROFS) else
             f"cannot be created: no folder can be made in {base} ({err.strerror})")
            + "; expected a folder under a writable parent.",
        ) from err
    return out


@contextlib.contextmanager
def atomic_output_dir(out_dir: str | Path, *, force: bool = False) -> Iterator[Path]:
    """Yield a temporary folder to fill; on success it becomes ``out_dir`` in one rename.

    Parameters
    ----------
    out_dir : str or pathlib.Path
        The folder to create (it may exist if empty, or, with ``force``, if rcopt wrote it).
    force : bool
        Replace an existing non-empty folder that rcopt wrote (the old one is moved aside first
        and deleted only after the new one is in place).

    Yields
    ------
    pathlib.Path
        The temporary folder (mode 755, beside ``out_dir``). The marker :data:`MARKER` is added
        to it before the rename.

    Raises
    ------
    OutputExistsError
        If ``out_dir`` may not be written, before anything is built.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "results"
    >>> with atomic_output_dir(target) as tmp:
    ...     _ = (tmp / "a.txt").write_text("done")
    >>> sorted(p.name for p in target.iterdir())
    ['.rcopt-output', 'a.txt']
    """
    out = check_output_dir(out_dir, force=force)
    parent = out.resolve().parent
    tmp: Path | None = None
    try:
        with deferred():
            parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=parent))
            os.chmod(tmp, 0o755)  # mkdtemp makes private folders; results are ordinary ones
        yield tmp
        (tmp / MARKER).write_text(
            f"Written by rcopt {__version__}. `force` (--force) may replace this folder.\n",
            encoding="utf-8",
        )
        check_output_dir(out, force=force)  # again: it may have changed during the work
        with deferred():
            _move_into_place(tmp, out, parent)
    except OSError as err:
        if isinstance(err, OutputExistsError):
            raise
        raise _refuse(
            out, "unwritable", f"could not be written ({err.strerror}); expected a writable folder."
        ) from err
    finally:
        if tmp is not None and tmp.exists():
            with deferred():
                shutil.rmtree(tmp, ignore_errors=True)


def _move_into_place(tmp: Path, out: Path, parent: Path) -> None:
    old = None
    if out.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=parent))
        os.replace(out, old / out.name)
    try:
        os.replace(tmp, out)
    except OSError:
        if old is not None:
            os.replace(old / out.name, out)  # put the old output back
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
