r"""Robustness a user plans with: the largest uniform mass error and payload with monotone learning.

Each margin is the largest size of a set of plants (every link mass and inertia within
``1 +- e`` times the model's; the plant of the file with a tip payload up to ``m_L``) for which
the learning verdict of :func:`rcopt.plant_ilc.plant_ilc_analysis` (with
:func:`rcopt.plant_ilc_bound.with_lifted_bound` for a Q-filter or delta >= 2) is still
"monotone" over the set's rho range. A larger set has a wider rho range and the bounds are
suprema over it, so the verdict is monotone in the size and a bisection finds it; the guided
bisection (:func:`_bisect_guided`) runs on cheap sampled guesses and proves only the two answers
its result rests on. docs/plant-certificate.md ("Robustness of the shipped painting design")
gives the method and the measured figures.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from rcopt.errors import InputError
from rcopt.ilc import q_filter_pole
from rcopt.ilc_convergence import IlcAnalysisSettings
from rcopt.plant_ilc import (
    InertiaRatioRange,
    _loop_gains,
    _mode_matrices,
    inertia_matrices,
    inertia_ratio_range,
    rk4_discretise,
    symbol_bound,
)
from rcopt.plant_ilc_bound import lifted_norm_at, lifted_plant_bound

if TYPE_CHECKING:  # pragma: no cover
    from rcopt.problem import ProblemSpec

__all__ = ["BisectionResult", "RobustnessMargins", "robustness_margins"]


@dataclass(frozen=True, kw_only=True)
class BisectionResult:
    """The largest size of a set for which learning is certified monotone.

    Attributes
    ----------
    certified_at : float
        Largest size certified (0 if even the smallest set fails).
    refused_at : float or None
        Smallest size refused found (None if the search limit was certified).
    limit : float
        Upper end of the search.
    evaluations : int
        Bounds computed.
    refused_attained : float or None
        At ``refused_at``: the largest value the refusing proof found attained (not a bound: a
        value that is there): the symbol's ``|g_rho|`` where the symbol bound refused, the
        trial operator's Lanczos norm ``||X_rho||_2`` where the finite-horizon lifted bound
        refused (Q-filter or delta >= 2; computed only where the symbol is below
        ``1 - margin``, as in the certificate). At or above ``1 - margin`` the refusal rests on
        that attained value, not on a bound that is too loose. None where it was not recorded.
    """

    certified_at: float
    refused_at: float | None
    limit: float
    evaluations: int
    refused_attained: float | None = None


@dataclass(frozen=True, kw_only=True)
class RobustnessMargins:
    """Robustness of monotone learning, each found by bisection.

    Attributes
    ----------
    uniform_scale_error : BisectionResult
        Largest e such that every plant with all link masses and inertias anywhere in
        ``[1 - e, 1 + e]`` times the model's (the ``[plant]`` geometry, no payload) is certified.
    payload_kg : BisectionResult
        Largest payload m_L such that the plant of the file with any tip payload in [0, m_L] is
        certified, kg.
    margin, accuracy : float
        As :func:`plant_ilc_analysis`.
    elapsed_s : float
        Wall time, s.
    n_samples : int or None
        The horizon N on which the finite-horizon lifted bound decided every size (a Q-filter
        or delta >= 2); None where the symbol bound decides (it covers every horizon).
    """

    uniform_scale_error: BisectionResult
    payload_kg: BisectionResult
    margin: float
    accuracy: float
    elapsed_s: float
    n_samples: int | None = None


class _IntervalCertifier:
    """Certify rho intervals, reusing the union of intervals already certified.

    A piece of a rho range is certified when the proven :func:`symbol_bound` over it is stable
    and below ``1 - margin``, and, with ``n_samples`` (a Q-filter or delta >= 2, where the
    symbol does not cover the horizon's end rows), when
    :func:`rcopt.plant_ilc_bound.lifted_plant_bound` also proves the trial's lifted operator
    below it: the verdict of :func:`plant_ilc_analysis` with
    :func:`rcopt.plant_ilc_bound.with_lifted_bound`. Both are suprema over the range, so a
    range is certified iff each piece of a cover of it is. Before the lifted bound of a piece,
    one Lanczos value at ``probe(lo, hi)`` (the rho where the guess is largest) can refuse it
    at once with a norm that is attained. ``attained`` holds the largest attained value found
    by the last refusal.
    """

    def __init__(self, gains: dict[str, Any], h: float, delta: int, qf: float | None,
                 margin: float, accuracy: float, *, n_samples: int | None = None,
                 settings: Any = None, probe: Any = None) -> None:
        self.gains, self.h, self.delta, self.qf = gains, h, delta, qf
        self.args = {**gains, "sample_time_s": h, "delta": delta, "q_filter_cutoff_hz": qf,
                     "accuracy": accuracy}
        self.threshold = 1.0 - margin
        self.n_samples, self.settings, self.probe = n_samples, settings, probe
        self.ok: tuple[float, float] | None = None
        self.count = 0
        self.lifted_count = 0
        self.attained: float | None = None

    def _lanczos(self, rho: float) -> float:
        """The trial operator's norm at one rho (Lanczos: attained, a lower bound)."""
        cfg = self.settings or IlcAnalysisSettings()
        return lifted_norm_at(rho, **self.gains, sample_time_s=self.h, delta=self.delta,
                              n_samples=self.n_samples, q_filter_cutoff_hz=self.qf,
                              settings=cfg)

    def _piece(self, lo: float, hi: float) -> bool:
        self.count += 1
        b = symbol_bound(rho_min=lo, rho_max=hi, decide_at=self.threshold, **self.args)
        if not (b.stable and b.upper < self.threshold):
            # the symbol's attained value (with a Q-filter or delta >= 2 the lifted bound is
            # computed only where the symbol is below the threshold, as in the certificate)
            self.attained = b.lower
            return False
        if self.n_samples is None:
            return True
        if self.probe is not None:
            val = self._lanczos(float(min(max(self.probe(lo, hi), lo), hi)))
            if val >= self.threshold:
                self.attained = val
                return False
        self.lifted_count += 1
        lb = lifted_plant_bound(**self.gains, sample_time_s=self.h, delta=self.delta,
                                n_samples=self.n_samples, rho_min=lo, rho_max=hi,
                                q_filter_cutoff_hz=self.qf, decide_at=self.threshold,
                                settings=self.settings)
        if not lb.decided:
            self.attained = lb.lower
        return lb.decided

    def __call__(self, lo: float, hi: float) -> bool:
        self.attained = None
        if self.ok is None:
            if not self._piece(lo, hi):
                return False
            self.ok = (lo, hi)
            return True
        a, b = self.ok
        if lo < a and not self._piece(lo, a):
            return False
        if hi > b and not self._piece(b, hi):
            return False
        self.ok = (min(a, lo), max(b, hi))
        return True


def _bisect(test: Any, limit: float, tol: float) -> BisectionResult:
    n0 = 0
    if not test(0.0):
        return BisectionResult(certified_at=0.0, refused_at=0.0, limit=limit, evaluations=1)
    n0 = 1
    lo, hi = 0.0, None
    x = limit / 64.0
    while x <= limit:  # bracket by doubling
        n0 += 1
        if test(x):
            lo = x
            x *= 2.0
        else:
            hi = x
            break
    if hi is None:
        if lo < limit:
            n0 += 1
            if test(limit):
                return BisectionResult(certified_at=limit, refused_at=None, limit=limit,
                                       evaluations=n0)
            hi = limit
        else:
            return BisectionResult(certified_at=lo, refused_at=None, limit=limit, evaluations=n0)
    while hi - lo > tol * max(hi, 1e-12):
        mid = 0.5 * (lo + hi)
        n0 += 1
        if test(mid):
            lo = mid
        else:
            hi = mid
    return BisectionResult(certified_at=lo, refused_at=hi, limit=limit, evaluations=n0)


class _SymbolEstimate:
    """Sampled ``max |Q (1 - z^delta H_rho(z))|`` over a rho interval: a guess, never a proof.

    The same RK4 mode loop as :func:`symbol_bound` (with the Q-filter's modulus where there is
    one), evaluated on :func:`symbol_bound`'s initial frequency grid, refined around its
    largest value, at the interval's ends and at the points ``ratio**k`` inside it (each rho
    once).
    """

    def __init__(self, gains: dict[str, Any], h: float, delta: int, ratio: float = 1.02,
                 q_filter_cutoff_hz: float | None = None) -> None:
        k = gains["observer_gain"]
        self.A0, self.A1, self.B0, self.B1 = _mode_matrices(
            float(gains["Kp"]), float(gains["Kd"]), None if k is None else float(k))
        n = self.A0.shape[0]
        self.C = np.zeros(n)
        self.C[:2] = [gains["kp"], gains["kd"]]
        self.h, self.delta, self.log_ratio = h, delta, math.log(ratio)
        self.a = (None if q_filter_cutoff_hz is None
                  else q_filter_pole(q_filter_cutoff_hz, h))
        nyq = math.pi / h
        self.w = np.unique(np.concatenate([
            [0.0], np.geomspace(0.05, nyq, 400), np.linspace(0.0, nyq, 401)]))
        self._memo: dict[float, float] = {}

    def _symbol(self, rho: float, w: np.ndarray) -> np.ndarray:
        Phi, Gam = rk4_discretise(self.A0 + rho * self.A1, self.B0 + rho * self.B1, self.h)
        z = np.exp(1j * w * self.h)
        M = z[:, None, None] * np.eye(Phi.shape[0])[None] - Phi[None]
        H = np.linalg.solve(M, np.broadcast_to(Gam, (w.size, Gam.size))[..., None])[..., 0] @ self.C
        g = np.abs(1.0 - z**self.delta * H)
        if self.a is not None:  # |Q| as in symbol_bound
            g *= (1.0 - self.a) ** 2 / (1.0 - 2.0 * self.a * np.cos(w * self.h) + self.a**2)
        return g

    def at(self, rho: float) -> float:
        """Sampled supremum over frequency at one rho."""
        if rho not in self._memo:
            g = self._symbol(rho, self.w)
            i = int(np.argmax(g))
            fine = np.linspace(self.w[max(i - 1, 0)], self.w[min(i + 1, self.w.size - 1)], 65)
            self._memo[rho] = float(max(g[i], np.max(self._symbol(rho, fine))))
        return self._memo[rho]

    def _points(self, lo: float, hi: float) -> list[float]:
        k = np.arange(math.ceil(math.log(lo) / self.log_ratio),
                      math.floor(math.log(hi) / self.log_ratio) + 1)
        return sorted({lo, hi} | {float(x) for x in np.exp(k * self.log_ratio) if lo < x < hi})

    def over(self, lo: float, hi: float) -> float:
        """Sampled supremum over frequency and ``[lo, hi]``."""
        return max(self.at(r) for r in self._points(lo, hi))

    def argmax(self, lo: float, hi: float) -> float:
        """The sampled rho of ``[lo, hi]`` where :meth:`over` is attained."""
        return max(self._points(lo, hi), key=self.at)


def _bisect_guided(
    guess: Any, prove: Any, limit: float, tol: float, *, roomy: bool = False
) -> tuple[BisectionResult, int]:
    """:func:`_bisect` with ``prove``'s verdicts, most of them guessed, the result proven.

    The bisection runs on the guesses (``guess(x)``), overridden by every verdict already
    proven. Its result rests on two answers: ``certified_at`` is certified and ``refused_at``
    is refused (or, if the smallest set fails, 0 refused). Those two are then proven
    (``prove(x)``); if a proof contradicts its guess, the bisection runs again with that
    verdict known, until the two answers it rests on are both proven. For a verdict that
    grows with the set (a larger set, a larger rho range and supremum), every other answer of
    that path then follows from the two proven ones, so the result is the one :func:`_bisect`
    gives with ``prove`` at every step, after two proofs instead of one per step. Returns the
    result and the number of bisections run.

    ``roomy``: claim ``certified_at = (1 - tol) refused_at`` instead of the bisection's lower
    end: a bracket of the same relative width whose certified end is as far from the
    transition as that width allows, which leaves the proof there the most room below the
    threshold (the lifted bound's cost grows fast as the room shrinks). Every proven verdict
    then also decides the guesses it implies by monotonicity (a refused size refuses every
    larger one, a certified size certifies every smaller one), so each re-run moves the
    bracket.
    """
    known: dict[float, bool] = {}
    runs = 0

    def told(x: float) -> bool:
        if x in known:
            return known[x]
        if roomy:
            if any(not v and y <= x for y, v in known.items()):
                return False
            if any(v and y >= x for y, v in known.items()):
                return True
        return bool(guess(x))

    while True:
        runs += 1
        res = _bisect(told, limit, tol)
        if res.refused_at == 0.0:
            claims = [(0.0, False)]
        else:
            if roomy and res.refused_at is not None and res.certified_at > 0.0:
                res = dataclasses.replace(res, certified_at=(1.0 - tol) * res.refused_at)
            claims = [(res.certified_at, True)]
            if res.refused_at is not None:
                claims.append((res.refused_at, False))
        consistent = True
        for x, expected in claims:
            if x not in known:
                known[x] = bool(prove(x))
            consistent = consistent and known[x] is expected
        if consistent:
            return res, runs


def robustness_margins(
    spec: ProblemSpec,
    *,
    margin: float = 1e-3,
    accuracy: float = 1e-4,
    relative_tolerance: float = 0.02,
    max_scale_error: float = 0.9,
    max_payload_kg: float = 100.0,
    duration_s: float | None = None,
    settings: Any = None,
) -> RobustnessMargins:
    """The largest uniform mass-and-inertia error and payload for which learning stays monotone.

    Each set grows with its size (a larger set has a larger rho range, and the bound is a
    supremum over it), so bisection on the size is valid. Sizes are found to
    ``relative_tolerance``; the verdict at each size is :func:`plant_ilc_analysis`'s (with
    :func:`rcopt.plant_ilc_bound.with_lifted_bound`): a proven :func:`symbol_bound` below
    ``1 - margin`` on the size's rho range, and with a Q-filter or delta >= 2 also the proven
    finite-horizon :func:`rcopt.plant_ilc_bound.lifted_plant_bound` over that range on the
    trial's N samples (the symbol does not cover the horizon's end rows there).

    How it is computed: the bisection first runs on guesses (the symbol, times the Q-filter's
    modulus where there is one, sampled on a frequency grid at rho points 2 % apart,
    "certified" when it stays ``accuracy`` below ``1 - margin``), then proves the two answers
    its result rests on, ``certified_at`` certified and ``refused_at`` refused; a proof that
    contradicts its guess is kept and the bisection runs again, until both are proven
    (:func:`_bisect_guided`). The rho intervals certified are shared by both margins (a rho
    interval proven for one set is proven for the other) and each proof covers only the part
    of a range not certified yet. With the lifted bound, a piece is first probed by one
    Lanczos value of the trial operator at the rho where the guess is largest: a value at or
    above ``1 - margin`` refuses it at once. The result is the one of a bisection with a
    proof at every step whenever the verdict grows with the set, with two or three bounds
    computed instead of about 28 on the painting task;
    :attr:`BisectionResult.evaluations` counts the bounds computed and
    :attr:`BisectionResult.refused_attained` the value the refusal rests on.

    Parameters
    ----------
    spec : ProblemSpec
        The problem (its ``[plant]`` geometry; the model ``[robot]``).
    margin, accuracy : float
        As :func:`plant_ilc_analysis`.
    relative_tolerance : float
        Relative width of the final bracket.
    max_scale_error, max_payload_kg : float
        Upper ends of the searches.
    duration_s : float or None
        The trial's duration, s (default ``spec.duration_s``): the horizon of the lifted bound
        with a Q-filter or delta >= 2 (not used otherwise).
    settings : IlcAnalysisSettings or None
        Lanczos and banded-Cholesky budgets of the lifted bound.

    Returns
    -------
    RobustnessMargins

    Raises
    ------
    InputError
        If the loop is not covered by the analysis (see :func:`plant_ilc_analysis`).

    Examples
    --------
    >>> from rcopt.problem import load_problem, problems_dir
    >>> m = robustness_margins(load_problem(problems_dir() / "painting.toml"))
    >>> u = m.uniform_scale_error
    >>> bool(0.2 < u.certified_at < u.refused_at < 0.25), m.n_samples is None
    (True, True)
    """
    t0 = time.perf_counter()
    gains, why = _loop_gains(spec)
    if gains is None:
        raise InputError(f"{spec.source}: robustness margins not computed: {why}.")
    if not margin > accuracy:
        raise InputError(f"margin = {margin!r} is not larger than accuracy = {accuracy!r}.")
    h = spec.simulation.sample_time_s
    delta = int(round(spec.ilc.Delta_s / h))
    qf = spec.ilc.q_filter_cutoff_hz
    # a Q-filter or delta >= 2: the finite-horizon lifted bound decides on the trial's N samples
    n_samples = (None if qf is None and delta in (0, 1)
                 else int(round((spec.duration_s if duration_s is None else duration_s) / h)))
    r = spec.robot
    true = spec.plant.resolved(r)
    model = inertia_matrices(r.masses, r.lengths, r.com or r.lengths, r.inertias)
    geom = (true["lengths"], true["com"])

    estimate = _SymbolEstimate(gains, h, delta, q_filter_cutoff_hz=qf)
    # a guess is "certified" where the sampled supremum leaves the bound's accuracy below
    # the threshold (the proof's upper bound may exceed the sampled value by up to accuracy)
    guess_below = 1.0 - margin - accuracy

    def uniform_range(e: float) -> InertiaRatioRange:
        lo, hi = 1.0 - e, 1.0 + e
        plants = [
            inertia_matrices((m1 * r.masses[0], m2 * r.masses[1]), *geom,
                             (i1 * r.inertias[0], i2 * r.inertias[1]))
            for m1, m2, i1, i2 in itertools.product(*[sorted({lo, hi})] * 4)
        ]
        return inertia_ratio_range(model, plants)

    def payload_range(m: float) -> InertiaRatioRange:
        plants = [inertia_matrices(true["masses"], *geom, true["inertias"], p)
                  for p in sorted({0.0, m})]
        return inertia_ratio_range(model, plants)

    # one certifier for both: a rho interval certified for one set is certified for the other
    cert = _IntervalCertifier(gains, h, delta, qf, margin, accuracy, n_samples=n_samples,
                              settings=settings, probe=estimate.argmax)
    results = []
    for rho_range, limit in ((uniform_range, max_scale_error), (payload_range, max_payload_kg)):
        count = cert.count
        attained: dict[float, float | None] = {}

        def guess(x: float, rho_range=rho_range) -> bool:
            rr = rho_range(x)
            return estimate.over(rr.rho_min, rr.rho_max) < guess_below

        def prove(x: float, rho_range=rho_range, attained=attained) -> bool:
            rr = rho_range(x)
            ok = cert(rr.rho_min, rr.rho_max)
            attained[x] = cert.attained
            return ok

        res, _ = _bisect_guided(guess, prove, limit, relative_tolerance,
                                roomy=n_samples is not None)
        results.append(dataclasses.replace(
            res, evaluations=cert.count - count,
            refused_attained=None if res.refused_at is None else attained.get(res.refused_at)))
    u, p = results
    return RobustnessMargins(
        uniform_scale_error=u, payload_kg=p, margin=margin, accuracy=accuracy,
        n_samples=n_samples, elapsed_s=time.perf_counter() - t0,
    )
