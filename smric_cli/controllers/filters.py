"""Causal per-axis filters for the RIC term ``eta1 * sigma`` of the SMRIC law (48).

The paper's ``eta1`` is a diagonal of convolution kernels acting on the sliding variable
(Notation 3).  Two kinds are offered:

* :class:`StaticGain` - a constant matrix (the kernel ``eta1_i delta(t)``).  The paper's
  ``eta1`` is diagonal; a full matrix is allowed because the numerical example's (25) uses one.
* :class:`LTIFilter` - one SISO transfer function per axis, realised in state space and
  discretised with :func:`scipy.signal.cont2discrete` for the step ``dt`` actually used.

Constructors for the helicopter designs of SPEC section 4:

* :func:`ric_lead` - the lead ``K(s) = K_L (T_L s + 1)/(kappa T_L s + 1)`` of (76) with
  ``K_L = a/(3 T^2)``, ``T_L = 3 T``, ``kappa = 1/3`` (the printed ``a/(3T)^2`` is a slip);
* :func:`ric_lead_eta1` - the framework's ``eta1 = K(s)/(a s)``: the control (75) subtracts
  ``L^-1{K(s)/s sigma}`` directly, and (48) writes the term as ``-alpha (eta1 * sigma)`` with
  ``alpha = a_n``, so in the framework's units ``eta1 = alpha^-1 K(s)/s``;
* :func:`first_order_q` - the RIC-ISMC of [38]: a static ``eta1 = 1/T_Q`` per axis, whose
  disturbance-to-estimate transfer is the first-order Q filter ``1/(T_Q s + 1)``.

:func:`estimate_transfer` gives ``Q = eta1/(s + eta1)``, the transfer from the lumped disturbance
to its estimate when ``k1 = 0`` (from ``sigma' = -eta1 sigma - a_n^-1 tau_dis``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, Sequence, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

Array = NDArray[np.float64]
#: A SISO transfer function as (numerator, denominator) coefficients, highest power first.
TF = tuple[Array, Array]


@runtime_checkable
class SigmaFilter(Protocol):
    """What the SMRIC law needs from ``eta1``: a causal map from ``sigma`` samples to ``eta1 * sigma``."""

    n: int

    def reset(self) -> None:
        """Return to zero initial conditions."""

    def step(self, sigma: Array, dt: float) -> Array:
        """Output for the current sample ``sigma`` and advance the state by ``dt``."""


@dataclass
class StaticGain:
    """``eta1 * sigma = eta @ sigma`` (no memory).

    Parameters
    ----------
    matrix
        ``(n, n)`` gain.  Build with :meth:`diagonal` for the paper's diagonal ``eta1``.
    """

    matrix: Array

    def __post_init__(self) -> None:
        self.matrix = np.atleast_2d(np.asarray(self.matrix, dtype=np.float64))
        if self.matrix.shape[0] != self.matrix.shape[1]:
            raise ValueError(f"a static eta1 must be square, got shape {self.matrix.shape}")

    @classmethod
    def diagonal(cls, gains: ArrayLike) -> "StaticGain":
        return cls(np.diag(np.atleast_1d(np.asarray(gains, dtype=np.float64))))

    @property
    def n(self) -> int:  # type: ignore[override]
        return int(self.matrix.shape[0])

    @property
    def is_diagonal(self) -> bool:
        return bool(np.all(self.matrix == np.diag(np.diag(self.matrix))))

    def reset(self) -> None:
        """A static gain has no state."""

    def step(self, sigma: Array, dt: float) -> Array:
        return self.matrix @ np.asarray(sigma, dtype=np.float64)


@dataclass
class LTIFilter:
    """One continuous-time SISO transfer function per axis, discretised on first use of each ``dt``.

    Parameters
    ----------
    tfs
        ``[(num_i, den_i)]``, one per axis, coefficients highest power first; each proper.
    method
        :func:`scipy.signal.cont2discrete` method.  ``"bilinear"`` (Tustin) is the default
        because it maps a positive-real filter to a positive-real discrete one, so the passivity
        form of (44) carries over to the sampled controller.

    Notes
    -----
    Output ordering: ``y_k = C x_k + D sigma_k``, then ``x_{k+1} = A x_k + B sigma_k``.
    """

    tfs: list[TF]
    method: str = "bilinear"
    _dt: float = field(default=-1.0, init=False, repr=False)
    _disc: list[tuple[Array, Array, Array, Array]] = field(default_factory=list, init=False, repr=False)
    _x: list[Array] = field(default_factory=list, init=False, repr=False)

    def __post_init__(self) -> None:
        clean: list[TF] = []
        for i, (num, den) in enumerate(self.tfs):
            num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=np.float64)), "f")
            den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=np.float64)), "f")
            if den.size == 0 or num.size == 0:
                raise ValueError(f"axis {i}: empty numerator or denominator")
            if num.size > den.size:
                raise ValueError(f"axis {i}: improper transfer function (not causal)")
            clean.append((num, den))
        self.tfs = clean
        self._ss = [signal.tf2ss(num, den) for num, den in clean]
        self.reset()

    @property
    def n(self) -> int:  # type: ignore[override]
        return len(self.tfs)

    def reset(self) -> None:
        self._x = [np.zeros(a.shape[0]) for a, *_ in self._ss]

    def _discretise(self, dt: float) -> None:
        self._disc = []
        for a, b, c, d in self._ss:
            if a.shape[0] == 0:  # a pure gain
                self._disc.append((a, b, c, d))
                continue
            ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), dt, method=self.method)
            self._disc.append((ad, bd, cd, dd))
        self._dt = dt

    def step(self, sigma: Array, dt: float) -> Array:
        if dt <= 0:
            raise ValueError(f"a dynamic eta1 needs dt > 0, got {dt}")
        if dt != self._dt:
            self._discretise(dt)
        sigma = np.asarray(sigma, dtype=np.float64)
        out = np.empty(self.n)
        for i, (ad, bd, cd, dd) in enumerate(self._disc):
            x = self._x[i]
            out[i] = (cd @ x)[0] + dd[0, 0] * sigma[i] if x.size else dd[0, 0] * sigma[i]
            if x.size:
                self._x[i] = ad @ x + bd[:, 0] * sigma[i]
        return out


def _poly(p: ArrayLike) -> Array:
    return np.atleast_1d(np.asarray(p, dtype=np.float64))


def ric_lead(a: Sequence[float], T: Sequence[float], kappa: float = 1.0 / 3.0) -> list[TF]:
    """The lead compensators ``K_i(s)`` of (76) with ``K_L = a/(3 T^2)``, ``T_L = 3 T``.

    Parameters
    ----------
    a
        Nominal inertias ``a_theta, a_psi`` (the diagonal of ``a_n``).
    T
        Time constants of the designed Q filters (77).
    kappa
        Lead ratio; ``1/3`` gives the 30 degree maximum lead at ``1/(T sqrt 3)``.
    """
    out: list[TF] = []
    for ai, ti in zip(a, T, strict=True):
        kl, tl = ai / (3.0 * ti * ti), 3.0 * ti
        out.append((_poly([kl * tl, kl]), _poly([kappa * tl, 1.0])))
    return out


def ric_lead_eta1(a: Sequence[float], T: Sequence[float], kappa: float = 1.0 / 3.0,
                  method: str = "bilinear") -> LTIFilter:
    """The framework's ``eta1_i(s) = K_i(s)/(a_i s)`` for the helicopter's I-SMRIC (75)."""
    tfs = [(num / ai, np.polymul(den, [1.0, 0.0])) for (num, den), ai in zip(ric_lead(a, T, kappa), a)]
    return LTIFilter(tfs, method=method)


def first_order_q(T_q: Sequence[float]) -> StaticGain:
    """Static ``eta1 = diag(1/T_Q)``: the RIC-ISMC with the first-order Q filter ``1/(T_Q s + 1)``."""
    return StaticGain.diagonal([1.0 / t for t in T_q])


def estimate_transfer(num: ArrayLike, den: ArrayLike) -> TF:
    """``Q = eta1/(s + eta1)`` for ``eta1 = num/den``: disturbance to its estimate, ``k1 = 0``.

    From ``sigma' = -eta1 sigma - alpha^-1 tau_dis`` (constant ``alpha``), the estimate
    ``tau_dis_hat = -alpha eta1 sigma`` relative to ``tau_dis`` is ``eta1/(s + eta1)``.
    """
    num, den = _poly(num), _poly(den)
    return num, np.polyadd(np.polymul([1.0, 0.0], den), num)
