"""Validators for the public boundary.

Each ``check_*`` helper takes the user's value and a name for messages, raises
:class:`rcopt.errors.InputError` (a ``ValueError``) saying what was received and what was
expected, and returns the cleaned value (a float or a float ``numpy.ndarray``), so callers write
``q = check_vector("q", q, size=n)``.

Examples
--------
>>> from rcopt._validation import check_vector
>>> check_vector("q", [0.5, -0.25], size=2)
array([ 0.5 , -0.25])
>>> check_vector("q", [0.5], size=2)
Traceback (most recent call last):
    ...
rcopt.errors.InputError: q has 1 entries; expected 2.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from rcopt.errors import InputError

__all__ = [
    "check_positive_settings",
    "check_scalar",
    "check_vector",
    "check_matrix",
    "check_increasing",
    "check_choice",
]


def _describe(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _first_bad(arr: np.ndarray, ok: np.ndarray) -> str:
    """``"[i] = v"`` of the first entry of a 1-D ``arr`` where ``ok`` is False."""
    i = int(np.argmin(ok))
    return f"[{i}] = {float(arr[i])!r}"


def _first_not_real(value: Any) -> str | None:
    """``"[i] = v"`` of the first entry of a flat sequence that is not a real number, if any."""
    if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
        return None
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
            return f"[{i}] = {_describe(v)}"
    return None


def check_scalar(
    name: str,
    value: Any,
    *,
    positive: bool = False,
    nonnegative: bool = False,
    integer: bool = False,
) -> float:
    """Return ``value`` as a finite float (or int when ``integer``), or raise InputError."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        kind = "an integer" if integer else "a real number"
        raise InputError(f"{name} = {_describe(value)}; expected {kind}.")
    if integer and not float(value).is_integer():
        raise InputError(f"{name} = {_describe(value)}; expected an integer.")
    out = int(value) if integer else float(value)
    if not np.isfinite(out):
        raise InputError(f"{name} = {_describe(value)}; expected a finite number.")
    if positive and not out > 0:
        raise InputError(f"{name} = {_describe(value)}; expected a positive number.")
    if nonnegative and not out >= 0:
        raise InputError(f"{name} = {_describe(value)}; expected a number >= 0.")
    return out


def check_vector(
    name: str,
    value: Any,
    *,
    size: int | None = None,
    min_size: int = 0,
    positive: bool = False,
    nonnegative: bool = False,
) -> np.ndarray:
    """Return ``value`` as a finite 1-D float array, or raise InputError.

    A scalar is accepted when ``size`` is 1. Sizes, signs and finiteness are checked.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        bad = _first_not_real(value)
        if bad is not None:  # one entry of a flat list: name it
            raise InputError(
                f"{name}{bad}; expected a real number (an entry of a vector)."
            ) from err
        raise InputError(
            f"{name} = {_describe(value)}; expected a vector of real numbers."
        ) from err
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise InputError(f"{name} has shape {arr.shape}; expected a 1-D vector.")
    if size is not None and arr.size != size:
        raise InputError(f"{name} has {arr.size} entries; expected {size}.")
    if arr.size < min_size:
        raise InputError(f"{name} has {arr.size} entries; expected at least {min_size}.")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}{_first_bad(arr, np.isfinite(arr))}; expected finite numbers "
                         "(no NaN or inf).")
    if positive and not np.all(arr > 0):
        raise InputError(f"{name}{_first_bad(arr, arr > 0)}; expected every entry > 0.")
    if nonnegative and not np.all(arr >= 0):
        raise InputError(f"{name}{_first_bad(arr, arr >= 0)}; expected every entry >= 0.")
    return arr


def check_matrix(name: str, value: Any, *, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Return ``value`` as a finite 2-D float array of the given shape, or raise InputError."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise InputError(
            f"{name} = {_describe(value)}; expected a matrix of real numbers."
        ) from err
    if arr.ndim != 2:
        raise InputError(f"{name} has shape {arr.shape}; expected a 2-D matrix.")
    if shape is not None and arr.shape != tuple(shape):
        raise InputError(f"{name} has shape {arr.shape}; expected {tuple(shape)}.")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} contains NaN or inf; expected finite numbers.")
    return arr


def check_increasing(name: str, value: Any, *, min_size: int = 2) -> np.ndarray:
    """Return ``value`` as a strictly increasing finite 1-D float array, or raise InputError."""
    arr = check_vector(name, value, min_size=min_size)
    steps = np.diff(arr)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0))
        raise InputError(
            f"{name} is not strictly increasing: entry {k} = {float(arr[k])!r} is followed by "
            f"{float(arr[k + 1])!r}; expected strictly increasing values."
        )
    return arr


def check_choice(name: str, value: Any, choices: Sequence[str]) -> str:
    """Return ``value`` if it is one of ``choices``, or raise InputError listing them."""
    if not isinstance(value, str) or value not in choices:
        listed = ", ".join(repr(c) for c in choices)
        raise InputError(f"{name} = {_describe(value)}; expected one of {listed}.")
    return value


def check_positive_settings(settings: Any) -> None:
    """Check every field of a settings dataclass: ``int`` fields whole numbers >= 1, the others
    finite numbers > 0; raise InputError naming ``Class.field``, the value and what is expected.

    Parameters
    ----------
    settings : dataclass instance
        A frozen settings dataclass whose fields are all positive numbers.

    Examples
    --------
    >>> import dataclasses
    >>> from rcopt._validation import check_positive_settings
    >>> @dataclasses.dataclass(frozen=True)
    ... class S:
    ...     steps: int = 3
    ...     tol: float = -1.0
    >>> check_positive_settings(S())
    Traceback (most recent call last):
        ...
    rcopt.errors.InputError: S.tol = -1.0; expected a number > 0.
    """
    import dataclasses
    import math

    name = type(settings).__name__
    for f in dataclasses.fields(settings):
        value = getattr(settings, f.name)
        if f.type in ("int", int):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"{name}.{f.name} = {value!r}; expected a whole number >= 1.")
        elif not (isinstance(value, int | float) and not isinstance(value, bool)
                  and math.isfinite(value) and value > 0):
            raise InputError(f"{name}.{f.name} = {value!r}; expected a number > 0.")

