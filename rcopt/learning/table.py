r"""The table form of a learning law for the deployed controller: the next trial's u_l as the
file the generated C package loads between trials.

The package of :mod:`rcopt.codegen` reads its feed-forward from a table of
``RCOPT_TABLE_SIZE = RCOPT_N_SAMPLES * RCOPT_N_JOINTS`` doubles, sample-major
(``u_l[k * RCOPT_N_JOINTS + j]`` is u_l of joint j at t_k, N m, the layout of its compiled-in
``rcopt_u_l_table``), and takes a new one between trials with
``rcopt_set_feedforward(&tables, u_l)``. Whatever law computes u_l (the PD law on the target
itself, or a model-based law on a host), the target needs only that table. The file written
here is exactly those doubles, little-endian IEEE 754, nothing else, so that the target's
loader is one ``fread`` and a size check::

    static double u_l[RCOPT_TABLE_SIZE];
    FILE *f = fopen("u_l.bin", "rb");
    size_t got = fread(u_l, sizeof(double), RCOPT_TABLE_SIZE + 1, f);  /* + 1: too long? */
    fclose(f);
    if (got == RCOPT_TABLE_SIZE) rcopt_set_feedforward(&tables, u_l);  /* between trials */

(a big-endian target swaps the bytes of each double).

A law that runs on a host (the gradient and norm-optimal laws need the model and CasADi)
updates from the trial's measurements, :class:`~rcopt.learning.TrialData`. The package's
example writes them with ``rcopt_example --u-l FILE --log LOG``: four tables of the same
layout one after the other, e = q_r - q, de = dq_r - dq, u_l and the observer's estimate
tau_hat (``rcopt_observer_estimate``); :func:`read_trial_log` reads them back. One trial of
the loop between host and target::

    trial = read_trial_log("trial.bin", n_samples, n_joints)   # the target's last trial
    state = law.update(state, trial)                            # on the host
    law_table(law, state, "u_l.bin")                            # the target loads it next
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from rcopt.errors import InputError
from rcopt.learning._interface import TrialData

__all__ = ["u_l_table_bytes", "write_u_l_table", "read_u_l_table", "law_table",
           "state_of_table", "read_trial_log", "TRIAL_LOG_FIELDS"]

#: The tables of a trial log, in file order (fields of :class:`~rcopt.learning.TrialData`).
TRIAL_LOG_FIELDS = ("e", "de", "u_l", "tau_hat")

#: The byte layout of a table: little-endian float64.
DTYPE = "<f8"


def _table(u_l: Any) -> np.ndarray:
    u = np.asarray(u_l, dtype=float)
    if u.ndim != 2 or u.shape[0] < 1 or u.shape[1] < 1 or not np.all(np.isfinite(u)):
        raise InputError(f"u_l has shape {u.shape}; expected finite values of shape "
                         "(N + 1, n_joints).")
    return u


def u_l_table_bytes(u_l: Any) -> bytes:
    """The table of ``u_l``, shape (N + 1, n_joints), N m, as the package loads it.

    Examples
    --------
    >>> import numpy as np
    >>> b = u_l_table_bytes(np.array([[1.0, 2.0], [3.0, 4.0]]))
    >>> len(b), np.frombuffer(b, "<f8").tolist()
    (32, [1.0, 2.0, 3.0, 4.0])
    """
    return np.ascontiguousarray(_table(u_l), dtype=DTYPE).tobytes()


def write_u_l_table(path: str | Path, u_l: Any) -> Path:
    """Write the table of ``u_l`` to ``path`` (atomically: a partial file is never seen).

    Parameters
    ----------
    path : str or pathlib.Path
        The file to write (replaced if it exists).
    u_l : array_like, shape (N + 1, n_joints)
        Learning input of the next trial, N m.

    Returns
    -------
    pathlib.Path
        ``path``.

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "u_l.bin"
    >>> _ = write_u_l_table(p, np.ones((3, 2)))
    >>> p.stat().st_size, float(read_u_l_table(p, 3, 2).sum())
    (48, 6.0)
    """
    target = Path(path)
    data = u_l_table_bytes(u_l)
    fd, tmp = tempfile.mkstemp(prefix=".u_l.", dir=target.parent or ".")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


def read_u_l_table(path: str | Path, n_samples: int, n_joints: int) -> np.ndarray:
    """Read a table written by :func:`write_u_l_table`, shape (n_samples, n_joints), N m.

    Raises
    ------
    InputError
        When the file does not hold exactly n_samples * n_joints doubles.
    """
    p = Path(path)
    data = p.read_bytes()
    expected = 8 * int(n_samples) * int(n_joints)
    if len(data) != expected:
        raise InputError(f"{p}: {len(data)} bytes; expected {expected} ({n_samples} samples x "
                         f"{n_joints} joints of 8-byte doubles).")
    return np.frombuffer(data, dtype=DTYPE).astype(float).reshape(n_samples, n_joints)


def law_table(law: Any, state: Any, path: str | Path) -> Path:
    """Write the u_l a learning law's state gives for the next trial
    (``law.learning_input(state)``, any :class:`~rcopt.learning.LearningLaw`) as its table.

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> from rcopt.ilc import AnticipatoryILC
    >>> from rcopt.learning import PDLaw
    >>> law = PDLaw(ilc=AnticipatoryILC(form="torque", kp=[5.0], kd=[0.0], delta=0,
    ...                                 sample_time_s=1e-3))
    >>> p = law_table(law, law.initial_state(4), pathlib.Path(tempfile.mkdtemp()) / "u.bin")
    >>> read_u_l_table(p, 4, 1).ravel().tolist()
    [0.0, 0.0, 0.0, 0.0]
    """
    return write_u_l_table(path, law.learning_input(state))


def read_trial_log(path: str | Path, n_samples: int, n_joints: int) -> TrialData:
    """Read the log of one trial the target wrote (``rcopt_example --u-l FILE --log LOG``) as
    the :class:`~rcopt.learning.TrialData` a learning law updates from.

    The file is the tables of :data:`TRIAL_LOG_FIELDS` one after the other, each
    ``n_samples * n_joints`` little-endian doubles, sample-major: e = q_r - q (rad),
    de = dq_r - dq (rad/s), the u_l applied (N m) and the observer's estimate tau_hat (N m).

    Raises
    ------
    InputError
        When the file does not hold exactly four such tables.

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "trial.bin"
    >>> _ = p.write_bytes(np.arange(24.0).astype("<f8").tobytes())
    >>> read_trial_log(p, 3, 2).tau_hat[:, 0].tolist()
    [18.0, 20.0, 22.0]
    """
    p = Path(path)
    data = p.read_bytes()
    size = 8 * int(n_samples) * int(n_joints)
    if len(data) != len(TRIAL_LOG_FIELDS) * size:
        raise InputError(
            f"{p}: {len(data)} bytes; expected {len(TRIAL_LOG_FIELDS) * size}, the tables "
            f"{', '.join(TRIAL_LOG_FIELDS)} of {n_samples} samples x {n_joints} joints of "
            "8-byte doubles."
        )
    tables = np.frombuffer(data, dtype=DTYPE).astype(float).reshape(
        len(TRIAL_LOG_FIELDS), n_samples, n_joints)
    return TrialData(**dict(zip(TRIAL_LOG_FIELDS, tables, strict=True)))


def state_of_table(law: Any, u_l: Any) -> Any:
    """The state of ``law`` whose learning input is ``u_l``, shape (N + 1, n_joints), N m: to
    continue learning from a table the target runs (the package's compiled-in u_l, say).

    :class:`~rcopt.learning.NormOptimalILC` and :class:`~rcopt.learning.GradientILC`: their
    state with that u_l and nothing learned yet about the model (the first update linearises
    around the trial it is given, as after trial 1); :class:`~rcopt.learning.PDLaw`: its v
    (w = M_n(q_r)^-1 u_l for the scaled law).

    Raises
    ------
    InputError
        For another law, or a u_l that is not finite of shape (N + 1, n_joints).

    Examples
    --------
    >>> import numpy as np
    >>> from rcopt.ilc import AnticipatoryILC
    >>> from rcopt.learning import PDLaw
    >>> law = PDLaw(ilc=AnticipatoryILC(form="torque", kp=[5.0], kd=[0.0], delta=0,
    ...                                 sample_time_s=1e-3))
    >>> law.learning_input(state_of_table(law, np.ones((3, 1)))).ravel().tolist()
    [1.0, 1.0, 1.0]
    """
    from rcopt.learning._interface import PDLaw
    from rcopt.learning.gradient import GradientILC, GradientState
    from rcopt.learning.norm_optimal import NormOptimalILC, NormOptimalState

    u = _table(u_l)
    if isinstance(law, NormOptimalILC):
        return NormOptimalState(u_l=u.copy())
    if isinstance(law, GradientILC):
        return GradientState(u_l=u.copy())
    if isinstance(law, PDLaw):
        if law.ilc.form == "torque":
            return u.copy()
        return np.linalg.solve(law.ilc.M_ref, u[:, :, None])[:, :, 0]
    raise InputError(f"state_of_table got a {type(law).__name__}; expected a PDLaw, "
                     "GradientILC or NormOptimalILC.")
