"""Atomic output folders: built beside the target, renamed into place in one step.

Every command that writes results (``simulate``, ``verify``, ``codegen``, ``design``) uses
:func:`atomic_output_dir`, so an output folder is either absent or complete, an existing
non-empty folder is replaced only when the caller says ``force``, and a failure leaves no
partial folder behind.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from rcopt.errors import OutputExistsError

__all__ = ["check_output_dir", "atomic_output_dir"]


def check_output_dir(out_dir: str | Path, *, force: bool = False) -> Path:
    """Raise :class:`OutputExistsError` unless ``out_dir`` may be written.

    Call it before long work, so that a bad ``--out`` fails at once.

    Parameters
    ----------
    out_dir : str or pathlib.Path
        The output folder.
    force : bool
        Allow replacing an existing non-empty folder.

    Returns
    -------
    pathlib.Path
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise OutputExistsError(f"--out {out}: exists and is not a folder; expected a folder path.")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise OutputExistsError(
            f"--out {out}: folder exists and is not empty; expected a new or empty folder "
            "(use --force to replace it)."
        )
    return out


@contextlib.contextmanager
def atomic_output_dir(out_dir: str | Path, *, force: bool = False) -> Iterator[Path]:
    """Yield a temporary folder to fill; on success it becomes ``out_dir`` in one rename.

    Parameters
    ----------
    out_dir : str or pathlib.Path
        The folder to create (it may exist if empty, or non-empty with ``force``).
    force : bool
        Replace an existing non-empty folder (the old one is moved aside first and deleted only
        after the new one is in place).

    Yields
    ------
    pathlib.Path
        The temporary folder (mode 755, beside ``out_dir``).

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
    ['a.txt']
    """
    out = check_output_dir(out_dir, force=force)
    parent = out.resolve().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=parent))
    os.chmod(tmp, 0o755)  # mkdtemp makes private folders; results are ordinary ones
    try:
        yield tmp
        check_output_dir(out, force=force)  # again: it may have changed during the work
        old = None
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=parent))
            os.replace(out, old / out.name)
        try:
            os.replace(tmp, out)
        except OSError as err:
            if old is not None:
                os.replace(old / out.name, out)  # put the old output back
            raise OutputExistsError(
                f"--out {out}: could not be created ({err.strerror}); expected a new or empty "
                "folder."
            ) from err
        finally:
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
