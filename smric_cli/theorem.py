"""Checks of Theorem 1's gain conditions (paper Section III, SPEC section 3), used by ``smric check``.

* (44) ``|sigma^T (eta1 * sigma)| >= rho ||sigma||^2``.  For a static gain this is pointwise and
  exact: with ``S = (eta1 + eta1^T)/2`` it holds for every ``sigma`` (and ``sigma^T (eta1 sigma)``
  is non-negative, as (57) needs) iff ``lambda_min(S) >= rho``; for the paper's diagonal
  ``eta1`` that is ``min_i eta1_i >= rho``.  For a dynamic per-axis filter the pointwise inequality
  cannot hold at every instant (a convolution's output can vanish while ``sigma`` does not), so it
  cannot be certified; what *can* be checked is the **integral (frequency-domain passivity)
  form** ``int_0^t sigma^T (eta1 * sigma) >= rho int_0^t ||sigma||^2`` for all ``t`` (zero initial
  filter state), which by Parseval holds iff ``inf_w Re eta1_i(jw) >= rho`` for every axis of a
  stable (poles in ``Re s < 0`` or simple at ``s = 0``) filter.  The report says which form it used.
* (45) ``eta2 >= beta sqrt(n)``; per-axis ``eta2`` uses ``min_i eta2_i``.
* (59) reaching-time bound ``||sigma(0)|| / beta``, valid when (44) and (45) hold.
* (62) Corollary 1's ``||eta1||_1 >= rho`` (implied by (44); reported as a consistency check):
  for a static gain the induced 2-norm (``max_i |eta1_i|`` when diagonal), for a filter the
  largest per-axis L1 norm of the impulse response (infinite with an integrator).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike
from scipy import signal

from smric_cli.controllers.filters import LTIFilter, StaticGain

__all__ = ["Condition", "TheoremCheck", "check_theorem", "eta1_condition", "eta2_condition",
           "corollary1_condition", "sliding_condition", "reaching_time_bound", "min_real_part", "l1_norm"]


@dataclass(frozen=True)
class Condition:
    """One condition's verdict.

    Attributes
    ----------
    key
        ``"44"``, ``"45"``, ``"62"`` or ``"sliding"``.
    label
        The inequality as text.
    holds
        Whether it holds.
    margin
        ``lhs - rhs`` (negative when it fails).
    lhs, rhs
        The two sides as evaluated.
    form
        How it was checked (``"pointwise"``, ``"integral (frequency-domain passivity) form"``...).
    detail
        One line of explanation.
    """

    key: str
    label: str
    holds: bool
    margin: float
    lhs: float
    rhs: float
    form: str
    detail: str


@dataclass(frozen=True)
class TheoremCheck:
    """All verdicts for one configuration, with the reaching-time bound and notes."""

    n: int
    rho: float
    beta: float
    k1: float
    k2: float
    conditions: tuple[Condition, ...]
    sigma0_norm: float | None = None
    reaching_time: float | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def ok(self) -> bool:
        return all(c.holds for c in self.conditions)

    @property
    def failed(self) -> tuple[Condition, ...]:
        return tuple(c for c in self.conditions if not c.holds)

    def condition(self, key: str) -> Condition:
        for c in self.conditions:
            if c.key == key:
                return c
        raise KeyError(key)

    def render(self) -> str:
        """A plain-text report: one line per condition, the reaching bound, notes, a verdict."""
        lines = [f"Theorem 1 check: n = {self.n}, rho = {_g(self.rho)}, beta = {_g(self.beta)}, "
                 f"k1 = {_g(self.k1)}, k2 = {_g(self.k2)}"]
        heads = [f"({c.key}) {c.label}" for c in self.conditions]
        width = max(len(h) for h in heads)
        for c, head in zip(self.conditions, heads):
            verdict = "holds" if c.holds else "FAILS"
            lines.append(f"  {head:<{width}}  {verdict}  margin {c.margin:+.6g}  [{c.form}]")
            lines.append(f"      {c.detail}")
        if self.reaching_time is not None and self.sigma0_norm is not None:
            valid = "" if all(c.holds for c in self.conditions if c.key in ("44", "45")) else \
                " - NOT guaranteed: (44)/(45) do not both hold"
            lines.append(f"  (59) reaching time <= ||sigma(0)|| / beta = {_g(self.sigma0_norm)} / "
                         f"{_g(self.beta)} = {_g(self.reaching_time)} s{valid}")
        for note in self.notes:
            lines.append(f"  note: {note}")
        if self.ok:
            lines.append("result: all conditions hold")
        else:
            lines.append("result: FAILED " + ", ".join(f"({c.key})" for c in self.failed))
        return "\n".join(lines)


def _g(v: float) -> str:
    return f"{v:.6g}"


def min_real_part(num: ArrayLike, den: ArrayLike, n_points: int = 4000) -> tuple[float, float]:
    """``inf_w Re H(jw)`` of ``H = num/den`` and where it occurs (``inf`` for the ``w -> inf`` limit).

    A log grid over six decades either side of the pole/zero magnitudes is evaluated with
    :func:`scipy.signal.freqresp`, plus the exact high-frequency limit.
    """
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=np.float64)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=np.float64)), "f")
    mags = np.abs(np.concatenate([np.roots(num), np.roots(den)])) if num.size + den.size > 2 else np.array([])
    mags = mags[mags > 1e-12]
    lo = (mags.min() if mags.size else 1.0) * 1e-6
    hi = (mags.max() if mags.size else 1.0) * 1e6
    w = np.logspace(math.log10(lo), math.log10(hi), n_points)
    _, h = signal.freqresp((num, den), w)
    re = h.real
    i = int(np.argmin(re))
    limit = num[0] / den[0] if num.size == den.size else 0.0  # Re H(j inf)
    if limit <= re[i]:
        return float(limit), math.inf
    return float(re[i]), float(w[i])


def _stable_for_passivity(den: np.ndarray) -> bool:
    """Poles in the open left half plane, or a simple pole at the origin (an integrator)."""
    poles = np.roots(np.trim_zeros(np.asarray(den, dtype=np.float64), "f"))
    at_zero = np.abs(poles) < 1e-9
    if at_zero.sum() > 1:
        return False
    return bool(np.all(poles[~at_zero].real < -1e-12))


def l1_norm(num: ArrayLike, den: ArrayLike) -> float:
    """L1 norm of the impulse response of ``num/den`` (``inf`` unless strictly stable)."""
    a, b, c, d = signal.tf2ss(num, den)
    if a.shape[0] == 0:
        return float(abs(d[0, 0]))
    poles = np.linalg.eigvals(a)
    if np.any(poles.real >= -1e-12):
        return math.inf
    horizon = 40.0 / float(np.min(-poles.real))
    t = np.linspace(0.0, horizon, 200001)
    _, h = signal.impulse((a, b, c, np.zeros_like(d)), T=t)
    return float(abs(d[0, 0]) + np.trapezoid(np.abs(h), t))


def _as_eta1(eta1: ArrayLike | StaticGain | LTIFilter, n: int) -> StaticGain | LTIFilter:
    if isinstance(eta1, (StaticGain, LTIFilter)):
        return eta1
    a = np.asarray(eta1, dtype=np.float64)
    if a.ndim == 0:
        return StaticGain(float(a) * np.eye(n))
    return StaticGain(np.diag(a) if a.ndim == 1 else a)


def eta1_condition(eta1: ArrayLike | StaticGain | LTIFilter, rho: float, n: int) -> Condition:
    """Condition (44) for a static gain (pointwise) or a per-axis LTI filter (integral form)."""
    f = _as_eta1(eta1, n)
    label = "|sigma^T (eta1*sigma)| >= rho ||sigma||^2"
    if isinstance(f, StaticGain):
        sym = 0.5 * (f.matrix + f.matrix.T)
        lhs = float(np.linalg.eigvalsh(sym).min())
        what = "min_i eta1_i" if f.is_diagonal else "lambda_min((eta1 + eta1^T)/2)"
        detail = f"{what} = {_g(lhs)} {'>=' if lhs >= rho else '<'} rho = {_g(rho)}"
        return Condition("44", label, lhs >= rho, lhs - rho, lhs, rho, "pointwise, static gain", detail)
    parts = []
    lhs = math.inf
    stable = True
    for i, (num, den) in enumerate(f.tfs):
        ok = _stable_for_passivity(den)
        stable &= ok
        value, at = min_real_part(num, den)
        lhs = min(lhs, value)
        where = "w -> inf" if math.isinf(at) else f"w = {_g(at)} rad/s"
        parts.append(f"axis {i + 1}: inf Re eta1(jw) = {_g(value)} at {where}" + ("" if ok else " (unstable filter)"))
    holds = stable and lhs >= rho
    detail = "; ".join(parts) + f"; rho = {_g(rho)}. The pointwise form cannot be certified for a dynamic filter"
    return Condition("44", label, holds, lhs - rho, lhs, rho,
                     "integral (frequency-domain passivity) form", detail)


def eta2_condition(eta2: ArrayLike, beta: float, n: int) -> Condition:
    """Condition (45) ``eta2 >= beta sqrt(n)`` (per-axis ``eta2``: its minimum)."""
    e2 = np.atleast_1d(np.asarray(eta2, dtype=np.float64))
    lhs = float(e2.min())
    rhs = beta * math.sqrt(n)
    what = "eta2" if e2.size == 1 else "min_i eta2_i"
    detail = f"{what} = {_g(lhs)} {'>=' if lhs >= rhs else '<'} beta sqrt(n) = {_g(beta)} * sqrt({n}) = {_g(rhs)}"
    return Condition("45", "eta2 >= beta sqrt(n)", lhs >= rhs, lhs - rhs, lhs, rhs, "pointwise", detail)


def corollary1_condition(eta1: ArrayLike | StaticGain | LTIFilter, rho: float, n: int) -> Condition:
    """Corollary 1's (62) ``||eta1||_1 >= rho``."""
    f = _as_eta1(eta1, n)
    if isinstance(f, StaticGain):
        lhs = float(np.linalg.norm(f.matrix, 2))
        what = "max_i |eta1_i|" if f.is_diagonal else "||eta1||_2 (induced)"
        form = "static gain"
    else:
        norms = [l1_norm(num, den) for num, den in f.tfs]
        lhs = max(norms)
        what = "max_i ||eta1_i||_L1 (impulse response)"
        form = "impulse-response L1 norm" + (" (unbounded: integrator or marginal pole)" if math.isinf(lhs) else "")
    detail = f"{what} = {_g(lhs)} {'>=' if lhs >= rho else '<'} rho = {_g(rho)}"
    margin = lhs - rho
    return Condition("62", "||eta1||_1 >= rho  (Corollary 1)", lhs >= rho, margin, lhs, rho, form, detail)


def sliding_condition(Lambda: Sequence[float], Gamma: Sequence[float]) -> Condition:
    """The sliding-mode error dynamics ``e'' + Lambda e' + Gamma e = 0`` of (73) are Hurwitz.

    Not a condition of Theorem 1 itself but what makes reaching the manifold useful: the margin is
    the slowest decay rate ``-max Re(root)``.
    """
    rates = []
    for lam, gam in zip(Lambda, Gamma, strict=True):
        rates.append(-float(np.max(np.roots([1.0, lam, gam]).real)))
    lhs = min(rates)
    detail = "slowest root of s^2 + Lambda_i s + Gamma_i has Re = " + _g(-lhs)
    return Condition("sliding", "e'' + Lambda e' + Gamma e = 0 Hurwitz", lhs > 0, lhs, lhs, 0.0,
                     "diagonal surface (73)", detail)


def reaching_time_bound(sigma0_norm: float, beta: float) -> float:
    """(59): ``||sigma(t)|| <= ||sigma(0)|| - beta t``, so the manifold is reached by ``||sigma(0)||/beta``."""
    if sigma0_norm == 0:
        return 0.0
    return math.inf if beta <= 0 else sigma0_norm / beta


def check_theorem(*, n: int, rho: float, beta: float, eta1: ArrayLike | StaticGain | LTIFilter,
                  eta2: ArrayLike, k1: float = 0.0, k2: float = 0.0, sigma0: ArrayLike | None = None,
                  Lambda: Sequence[float] | None = None, Gamma: Sequence[float] | None = None) -> TheoremCheck:
    """Check (44), (45) and (62), and the reaching-time bound, for one gain set.

    Parameters
    ----------
    n
        Number of sliding variables.
    rho
        Disturbance magnitude of Assumption 1 (40).
    beta
        Desired reaching rate (45).
    eta1
        Static gain (scalar, diagonal, matrix, :class:`StaticGain`) or an :class:`LTIFilter`.
    eta2
        Switching gain, scalar or per axis.
    k1, k2
        Assumption 1's constants (they enter the law, not the conditions).
    sigma0
        ``||sigma(0)||`` or ``sigma(0)``, for the reaching bound.
    Lambda, Gamma
        Optional diagonal surface gains: adds the Hurwitz check of the sliding dynamics.
    """
    f = _as_eta1(eta1, n)
    if f.n != n:
        raise ValueError(f"eta1 has {f.n} axes, n = {n}")
    e2 = np.atleast_1d(np.asarray(eta2, dtype=np.float64))
    if e2.size not in (1, n):
        raise ValueError(f"eta2 needs 1 or {n} values, got {e2.size}")
    conds = [eta1_condition(f, rho, n), eta2_condition(e2, beta, n), corollary1_condition(f, rho, n)]
    if Lambda is not None and Gamma is not None:
        conds.append(sliding_condition(Lambda, Gamma))
    notes = []
    if float(e2.min()) >= beta and not conds[1].holds:
        notes.append("since ||sigma||_1 >= ||sigma||_2, eta2 >= beta already gives (55); (45) as printed "
                     "is conservative by sqrt(n), but it is what Theorem 1 states, so it is what is checked")
    if isinstance(f, LTIFilter):
        notes.append("(44) for a dynamic eta1 is checked in its integral (passivity) form, not pointwise")
    if rho == 0:
        notes.append("rho = 0: Assumption 1 with k1 = k2 = 0 then asks for a vanishing disturbance; a bounded "
                     "non-vanishing one must be dominated by the switching term (k2 > 0) or gives only "
                     "ultimate boundedness (Remark 4)")
    s0 = None
    tr = None
    if sigma0 is not None:
        s0 = float(np.linalg.norm(np.atleast_1d(np.asarray(sigma0, dtype=np.float64))))
        tr = reaching_time_bound(s0, beta)
    return TheoremCheck(n=n, rho=float(rho), beta=float(beta), k1=float(k1), k2=float(k2),
                        conditions=tuple(conds), sigma0_norm=s0, reaching_time=tr, notes=tuple(notes))
