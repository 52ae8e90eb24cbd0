r"""A physical lower bound on the CE 150 azimuth tracking error: the least RMS any law could reach.

For each plant of the bar (:func:`~smric_cli.studies.criterion.plant_params`, one seed one plant), the
least azimuth RMS error ``psi - psi_ref`` after the bar's onset that **any** control law could reach,
given perfect knowledge of the plant, perfect sensing and the tail command bounded by ``|u2| <= 1``.
It is the evidence for a design statement of the kind "no causal law without preview can pass plant X":
a plant whose bound is at or above the bar's azimuth limit fails the bar under every law.

The problem
    Each transition ``n`` of the azimuth reference (the config's ``[reference] psi``, a
    ``smooth_square``: ``a + (b - a) q(tau)``, ``q = 10 tau^3 - 15 tau^4 + 6 tau^5``,
    ``tau = (t - t_n) / rise``) that starts at or after the bar's onset and before the end of the run
    contributes ``E_n``, the least integral of ``e^2`` over its window, and

    .. math:: \mathrm{RMS}_{bound} = \sqrt{\textstyle\sum_n E_n / (\mathrm{duration} - \mathrm{onset})}.

    The plant starts the window at rest at ``psi = a``, the tail motor at the speed whose torque
    cancels the main rotor's reaction.  **Without preview** (``preview = 0``) the command may not move
    before the transition starts (it knows the whole transition once it has begun); **with a preview of
    P seconds** the window, and the command, start ``P`` s earlier.  The window ends ``window`` s after
    the transition starts (4 s: the optimal command has settled long before), or earlier at the next
    window or the end of the run; windows never overlap, and error before the onset does not count.
    Leaving out the error outside the windows only lowers the sum.
The model (the azimuth part of :mod:`smric_plants.ce150.dynamics`)
    ``w2 = u2 / (T2 s + 1)^2``, stepped exactly for a command held over each step ``h`` (the two lags'
    zero-order hold, ``e = exp(-h / T2)``: ``w <- u + (w - u) e + (m - u)(h / T2) e``,
    ``m <- u + (m - u) e``); tail torque ``a2 w|w| + b2 w``;
    ``I_psi sin(theta) psi'' = tau2 - B_psi psi' - C_psi coulomb(psi') - tau_r`` (the Coulomb term
    ramped over ``v_coulomb``), stepped semi-implicitly (``psi'`` first, then ``psi`` with the new
    ``psi'``); ``tau_r = K_r w1`` the steady reaction of the main rotor holding gravity
    ``tau_g (1 + w_g) sin(theta)`` (:func:`~smric_plants.ce150.dynamics.rotor_inverse`).  The ballast
    ``w_g`` is the config's at the transition's start, reversed on odd plant seeds when the bar
    alternates it (:attr:`~smric_cli.studies.criterion.Criterion.alternate`).
What is left out, and which way it errs
    The elevation is frozen at its reference's value at the transition's start (80 or 100 deg in the
    shipped config; ``sin`` is the same at both).  The true elevation moves (its own transitions, the
    wind, the controller's error), and through ``sin(theta)`` the azimuth inertia is larger whenever
    theta is nearer 90 deg: the frozen ``sin 80`` is the smallest inertia on the reference, so the
    inertia is generous (the bound is lower than with the moving elevation).  The main rotor's reaction
    is held at its steady value: its transients (the lead ``(T0r s + 1)/(Tpr s + 1)`` after the elevation
    moves or the ballast steps at 30 s, one second before the 31 s transition) are left out.  A law could
    in principle steer the azimuth with ``u1`` through that reaction, at the elevation's expense; the
    bound does not allow it, so it is a bound over laws that leave the main rotor to the elevation, and
    only approximately one over all laws.  The azimuth torque disturbance ``w_psi`` (zero in the shipped
    config) and the azimuth stops are left out.
Numerics
    The command is one value per step ``h`` (default 2 ms; halving it changes ``E`` by less than 1 %,
    0.5 % on the nominal plant, tested), bounded by ``[-1, 1]``; ``E`` is minimised by L-BFGS-B with the
    exact gradient of the discrete cost (an adjoint sweep, checked against central differences in the
    tests) from two starts, the hover command and a clipped bang-bang start (full towards the target for
    0.4 of the rise, full back until 0.87 of it, then hover), the better of the two then polished by a
    restart on the cost scaled to 1, repeated while it gains (:func:`transition_bound`).  The optimiser
    is local, so each ``E`` is the best of what it found: an **upper estimate** of the true minimum,
    never above the cost of the two starts themselves, and the bound is a lower bound of any law's error
    only as far as the optimiser found the minimum.  Where the bound is near the bar's limit the runs
    from the two starts agree to about 0.1 %; far below it (bounds of a few hundredths of a degree, or a
    preview of 0.5 s, where the least cost is near zero) the problem's poor conditioning (four
    integrations from ``u`` to ``psi``) leaves the estimate a few per cent (and, near zero, ~1e-8 rad^2 s
    per transition) above what longer runs find.

The kernel is compiled by :func:`smric_cli.kernels.jit.inline` (numba, numpy's error model, no disk
cache: the project's one compile cache is the generated loops'; a process compiles it in about a second,
small beside a study of minutes); it is not a plant or law core, so the generated loops of
:mod:`smric_cli.loopgen` have no use for it.  With ``SMRIC_NO_JIT=1`` or without numba it runs as Python
(slowly).
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np

from smric_cli.errors import ConfigError
from smric_cli.kernels.jit import as_python, inline
from smric_cli.signals import Signal
from smric_cli.validate import number
from smric_plants.ce150.dynamics import coulomb, hover_inputs, rotor_torque
from smric_plants.ce150.params import Params

_hover = as_python(hover_inputs)  # called from Python per transition: no compile for it

#: Default command step [s].
STEP = 0.002
#: Most command steps per transition (``(window + preview) / step``; the arrays are sized by it).
MAX_STEPS = 100_000
#: Default window after each transition's start [s].
WINDOW = 4.0
#: The bang-bang start: full towards the target until this share of the rise, full back until the second.
BANG = (0.4, 1.3 / 1.5)
#: The optimiser's starts.
STARTS = ("hover", "bang")
#: L-BFGS-B's options (tight: the cost is ~1e-3 and scipy's tolerances are relative to max(|f|, 1)).
LBFGSB = {"maxiter": 20000, "maxfun": 40000, "ftol": 1e-15, "gtol": 1e-12}
#: The polishing run's options, on the cost divided by the best start's (:func:`transition_bound`).
POLISH = {"maxiter": 20000, "maxfun": 40000, "ftol": 1e-12, "gtol": 1e-9}
#: At most this many polishing runs, each from the last, while each lowers the cost by at least POLISH_GAIN.
POLISH_ROUNDS = 3
POLISH_GAIN = 0.01

__all__ = ["BANG", "LBFGSB", "POLISH", "POLISH_GAIN", "POLISH_ROUNDS", "STARTS", "STEP", "WINDOW", "LimitResult",
           "PlantBound", "Problem", "Transition", "TransitionBound", "cost_grad", "limit", "limit_markdown",
           "one_blas_thread", "plant_bound", "problem", "transition_bound", "transitions"]


@inline
def cost_grad(u: np.ndarray, r: np.ndarray, q: np.ndarray, h: float, a2: float, b2: float, B: float, C: float,
              vc: float, T2: float, tau_r: float, aps: float, m0: float, w0: float,
              ps0: float) -> tuple[float, np.ndarray]:
    """The discrete cost ``sum_k q_k (psi_k - r_k)^2`` of the commands ``u`` and its exact gradient.

    Parameters
    ----------
    u
        ``(n,)`` tail commands [MU], one per step, held over it.
    r
        ``(n + 1,)`` the reference at the steps' ends (``r[0]`` at the window's start).
    q
        ``(n + 1,)`` the quadrature weights [s] (trapezoid, zero before the onset).
    h
        The step [s].
    a2, b2, B, C, vc, T2
        Tail rotor coefficients, azimuth viscous and Coulomb friction, the Coulomb ramp, the tail lag.
    tau_r
        The main rotor's steady reaction torque [Nm].
    aps
        The azimuth inertia ``I_psi sin(theta)``.
    m0, w0, ps0
        The start: the motor's two lag states [MU] and the azimuth [rad] (at rest).

    Returns
    -------
    J, g
        The cost [rad^2 s] and ``dJ/du`` (``(n,)``), by an adjoint sweep backward over the steps.
    """
    n = u.shape[0]
    e = math.exp(-h / T2)
    c = h / T2
    M = np.empty(n + 1)
    W = np.empty(n + 1)
    D = np.empty(n + 1)  # the error psi - r, stepped itself (not psi): its rounding is of its own size
    V = np.empty(n + 1)
    M[0] = m0
    W[0] = w0
    D[0] = ps0 - r[0]
    V[0] = 0.0
    J = q[0] * D[0] ** 2
    for k in range(n):
        w = W[k]
        v = V[k]
        tau = rotor_torque(w, a2, b2)  # the plant's own characteristic and friction (the adjoint below
        fr = B * v + C * coulomb(v, vc)  # differentiates them by hand: 2 a |w| + b, and B + C / vc on the ramp)
        V[k + 1] = v + h * (tau - fr - tau_r) / aps
        D[k + 1] = D[k] + (h * V[k + 1] - (r[k + 1] - r[k]))
        W[k + 1] = u[k] + (w - u[k]) * e + (M[k] - u[k]) * c * e
        M[k + 1] = u[k] + (M[k] - u[k]) * e
        J += q[k + 1] * D[k + 1] ** 2
    g = np.zeros(n)
    gm = 0.0
    gw = 0.0
    gp = 0.0
    gv = 0.0
    for k in range(n - 1, -1, -1):
        # (gp, gv, gw, gm) = dJ/d(state k+1); D[k+1] = D[k] + h V[k+1] - (r[k+1] - r[k]) and the cost at k+1
        gp += 2.0 * q[k + 1] * D[k + 1]
        gv += h * gp
        # V[k+1] = V[k] + h (tau(W[k]) - fr(V[k]) - tau_r) / aps
        gtau = gv * h / aps
        v = V[k]
        dfr = B + (C / vc if abs(v) < vc else 0.0)
        gv_k = gv - gv * h / aps * dfr
        gw_k = gtau * (2.0 * a2 * abs(W[k]) + b2)
        # W[k+1] = u (1 - e - c e) + W e + M c e;  M[k+1] = u (1 - e) + M e
        g[k] = gw * (1.0 - e - c * e) + gm * (1.0 - e)
        gw_k += gw * e
        gm_k = gw * c * e + gm * e
        gm = gm_k
        gw = gw_k
        gv = gv_k
    return J, g


# ------------------------------------------------------------------------------ the transitions

@dataclass(frozen=True)
class Transition:
    """One transition of the azimuth reference and its window.

    Attributes
    ----------
    start
        ``t_n``, when the reference starts to move [s].
    a, b, rise
        From ``a`` to ``b`` [rad] in ``rise`` [s].
    t0, t1
        The window [s]: ``t0 = start - preview``, ``t1`` at most ``start + window``.
    sin_theta
        ``sin`` of the elevation reference at ``start`` (floored as the plant floors it).
    w_g
        The ballast (fraction of the gravity torque) at ``start`` on even plant seeds.
    alternate
        The ballast is reversed on odd plant seeds.
    onset
        Error before this time [s] does not count.
    reference
        The azimuth reference itself (a ``smooth_square``): its values over the window are the move.
    """

    start: float
    a: float
    b: float
    rise: float
    t0: float
    t1: float
    sin_theta: float
    w_g: float
    alternate: bool
    onset: float
    reference: Signal


def transitions(cfg: Mapping[str, Any], preview: float = 0.0, window: float = WINDOW,
                step: float = STEP) -> tuple[tuple[Transition, ...], float, float]:
    """The transitions the bar judges, with their windows; and the run's duration and the bar's onset.

    Parameters
    ----------
    cfg
        A CE 150 config (its ``[reference] psi`` must be a ``smooth_square``).
    preview, window, step
        [s]; a ConfigError naming ``--preview`` (< 0, or so long that the window would start inside the
        previous transition), ``--window`` (<= 0) or ``--step`` (<= 0 or not below a tenth of the rise).

    Returns
    -------
    transitions, duration, onset
        The transitions starting in ``[onset, duration)``, in time order.
    """
    from smric_cli.config import build_run
    from smric_cli.signals import SmoothSquare
    from smric_cli.studies.ce150 import bar_criterion

    from smric_plants.ce150.dynamics import SIN_FLOOR

    preview = number(preview, "--preview", nonneg=True)
    window = number(window, "--window", positive=True)
    step = number(step, "--step", positive=True)
    run = build_run(dict(cfg), "study")
    plant = run.plant
    if plant.name != "ce150":
        raise ConfigError(f"the limit study is of the CE 150's azimuth, got plant {plant.name!r}", "plant.name")
    crit = bar_criterion(cfg)
    sc = run.scenario
    if sc.duration <= crit.onset:
        raise ConfigError(f"the run ({sc.duration} s) must outlast the bar's onset ({crit.onset} s)", "sim.duration")
    ref = sc.references[plant.outputs.index("psi")]
    if not isinstance(ref, SmoothSquare) or not math.isfinite(ref.period):
        raise ConfigError(f"the limit study needs a smooth_square azimuth reference, got {ref!r}", "reference.psi")
    if step > ref.rise / 10:
        raise ConfigError(f"must resolve the {ref.rise} s transition: at most {ref.rise / 10:g} s, got {step}",
                          "--step")
    if (window + preview) / step > MAX_STEPS:  # each transition's arrays are sized by it
        raise ConfigError(f"gives {(window + preview) / step:.3g} command steps per transition, more than "
                          f"{MAX_STEPS:g}: at least {(window + preview) / MAX_STEPS:g} s", "--step")

    half = 0.5 * ref.period
    if preview > half - ref.rise:
        raise ConfigError(f"must leave the previous transition at rest: at most {half - ref.rise:g} s "
                          f"(half the period less the rise), got {preview}", "--preview")
    theta = sc.references[plant.outputs.index("theta")]
    w_g = sc.disturbances[plant.disturbances.index("w_g")]
    init = 0.5 * (ref.low + ref.high) if math.isnan(ref.initial) else ref.initial
    starts = []
    k = 0
    while ref.start + k * half < sc.duration:
        t = ref.start + k * half
        a = init if k == 0 else (ref.high if k % 2 == 1 else ref.low)
        b = ref.high if k % 2 == 0 else ref.low
        starts.append((t, a, b))
        k += 1
    out = []
    for i, (t, a, b) in enumerate(starts):
        if t < crit.onset:
            continue
        t1 = min(t + window, sc.duration, starts[i + 1][0] - preview if i + 1 < len(starts) else math.inf)
        at = np.array([t])
        out.append(Transition(start=t, a=float(a), b=float(b), rise=float(ref.rise), t0=t - preview, t1=float(t1),
                              sin_theta=max(math.sin(float(theta(at)[0])), SIN_FLOOR), w_g=float(w_g(at)[0]),
                              alternate="w_g" in crit.alternate, onset=crit.onset, reference=ref))
    return tuple(out), float(sc.duration), float(crit.onset)


# ------------------------------------------------------------------------------ one transition

@dataclass
class Problem:
    """One transition on one plant, discretised: :func:`cost_grad`'s arguments and the hover command."""

    n: int
    h: float
    t: np.ndarray
    r: np.ndarray
    q: np.ndarray
    args: tuple[Any, ...]
    hover: float
    #: The index of the step at which the reference starts to move.
    k_start: int
    #: The transition's rise [s].
    rise: float

    def cost(self, u: np.ndarray) -> float:
        """The cost [rad^2 s] of the commands ``u``."""
        return float(cost_grad(np.ascontiguousarray(u, dtype=np.float64), *self.args)[0])

    def start(self, kind: str, direction: float) -> np.ndarray:
        """A feasible start: ``hover``, or ``bang`` (the clipped bang-bang of the module docstring)."""
        x0 = np.full(self.n, self.hover)
        if kind == "bang":
            k1 = self.k_start + int(round(BANG[0] * self.rise / self.h))
            k2 = self.k_start + int(round(BANG[1] * self.rise / self.h))
            x0[self.k_start:k1] = direction
            x0[k1:k2] = -direction
        elif kind != "hover":
            raise ValueError(f"unknown start {kind!r}")
        return x0


def problem(p: Mapping[str, float], tr: Transition, h: float, ballast_sign: float = 1.0) -> Problem:
    """The transition ``tr`` on the plant of parameters ``p`` (names of the CE 150's), step ``h``.

    ``ballast_sign`` is -1 on an odd plant seed when the bar alternates the ballast.
    """
    n = max(1, int(round((tr.t1 - tr.t0) / h)))
    t = tr.t0 + np.arange(n + 1) * h
    r = np.asarray(tr.reference(t), dtype=np.float64)  # the move itself: the window holds no other
    q = np.full(n + 1, h)
    q[0] = q[-1] = 0.5 * h
    q[t < tr.onset - 1e-9 * h] = 0.0
    s = tr.sin_theta
    wg = tr.w_g * ballast_sign
    # the plant's hover at this elevation and ballast (gravity tau_g (1 + w_g) sin theta, folded into tau_g)
    w1, w2h = _hover(math.pi / 2, Params(**{**p, "tau_g": p["tau_g"] * (1.0 + wg) * s}))
    tau_r = p["K_r"] * w1
    args = (r, q, float(h), p["a2"], p["b2"], p["B_psi"], p["C_psi"], p["v_coulomb"], p["T2"], float(tau_r),
            p["I_psi"] * s, float(w2h), float(w2h), tr.a)
    return Problem(n=n, h=float(h), t=t, r=r, q=q, args=tuple(float(a) if isinstance(a, (int, float)) else a
                                                               for a in args),
                   hover=float(w2h), k_start=int(round((tr.start - tr.t0) / h)), rise=float(tr.rise))


@dataclass(frozen=True)
class TransitionBound:
    """The optimiser's answer on one transition.

    Attributes
    ----------
    E
        The least cost found [rad^2 s] (the best start's).
    E_starts
        Per start (:data:`STARTS`), the cost the optimiser reached from it.
    E_feasible
        Per start, the cost of the start itself (hover, the clipped bang-bang): ``E`` is at most each.
    iterations
        Per start, L-BFGS-B's iterations (and the polishing run's, last).
    """

    E: float
    E_starts: tuple[float, ...]
    E_feasible: tuple[float, ...]
    iterations: tuple[int, ...]
    command: np.ndarray = field(repr=False, compare=False)


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """BLAS on one thread inside the block (as the ``smric`` program runs it; threadpoolctl finds every
    BLAS that numpy and scipy loaded): L-BFGS-B's small vector operations on 2 threads took ten times as
    long, the helper thread spinning on the other core."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield


def _scaled(u: np.ndarray, scale: float, *args: Any) -> tuple[float, np.ndarray]:
    J, g = cost_grad(u, *args)
    return J * scale, g * scale


def _minimised(pb: Problem, starts: Sequence[str], polish: bool,
               minimize: Callable[..., Any]) -> tuple[tuple[float, np.ndarray], list[float], list[float], list[int]]:
    """:func:`transition_bound`'s runs: the best ``(E, command)``; per start its result and its own cost; the
    iterations."""
    a = pb.args[-1]
    b = float(pb.r[-1])
    direction = 1.0 if b > a else -1.0
    bounds = [(-1.0, 1.0)] * pb.n
    best: tuple[float, np.ndarray] | None = None
    es, ef, its = [], [], []
    for kind in starts:
        x0 = pb.start(kind, direction)
        ef.append(pb.cost(x0))
        sol = minimize(cost_grad, x0, args=pb.args, jac=True, method="L-BFGS-B", bounds=bounds, options=dict(LBFGSB))
        x = np.clip(sol.x, -1.0, 1.0)
        f = pb.cost(x)
        es.append(f)
        its.append(int(sol.nit))
        if best is None or f < best[0]:
            best = (f, x)
    assert best is not None
    for _ in range(POLISH_ROUNDS if polish else 0):
        if best[0] <= 0:
            break
        sol = minimize(_scaled, best[1], args=(1.0 / best[0], *pb.args), jac=True, method="L-BFGS-B", bounds=bounds,
                       options=dict(POLISH))
        x = np.clip(sol.x, -1.0, 1.0)
        f = pb.cost(x)
        its.append(int(sol.nit))
        gain = 1.0 - f / best[0]
        if f < best[0]:
            best = (f, x)
        if gain < POLISH_GAIN:
            break
    return best, es, ef, its


def transition_bound(pb: Problem, starts: Sequence[str] = STARTS, polish: bool = True) -> TransitionBound:
    """Minimise :func:`cost_grad` over the commands in ``[-1, 1]`` from each of ``starts`` (L-BFGS-B).

    ``polish``: restart from the best with the cost divided by its value (:data:`POLISH`), up to
    :data:`POLISH_ROUNDS` times while each round lowers it by :data:`POLISH_GAIN` or more; scipy's
    tolerances are relative to ``max(|f|, 1)``, so on a plant whose least cost is far below 1 the first
    runs stop early, and a fresh start on the scaled cost (a new curvature memory too) goes on.
    """
    from scipy.optimize import minimize

    with one_blas_thread():
        best, es, ef, its = _minimised(pb, starts, polish, minimize)
    return TransitionBound(E=best[0], E_starts=tuple(es), E_feasible=tuple(ef), iterations=tuple(its),
                           command=best[1])


# ------------------------------------------------------------------------------ plants

@dataclass(frozen=True)
class PlantBound:
    """One plant's bound: ``E`` per transition [rad^2 s] and the RMS bound [rad]."""

    seed: int
    E: tuple[float, ...]
    rms: float
    iterations: int


def plant_bound(task: tuple[int, Mapping[str, float], tuple[Transition, ...], float, float, float]) -> PlantBound:
    """One executor task: ``(seed, params, transitions, step, duration, onset)`` to a :class:`PlantBound`."""
    seed, p, trs, h, duration, onset = task
    sign = -1.0 if int(seed) % 2 == 1 else 1.0
    Es, its = [], 0
    for tr in trs:
        res = transition_bound(problem(p, tr, h, sign if tr.alternate else 1.0))
        Es.append(res.E)
        its += sum(res.iterations)
    return PlantBound(seed=int(seed), E=tuple(Es), rms=math.sqrt(sum(Es) / (duration - onset)), iterations=its)


@dataclass
class LimitResult:
    """The bound on plants ``seeds`` (row ``i`` is plant ``seeds[i]``) against the bar's azimuth limit."""

    seeds: tuple[int, ...]
    param_names: tuple[str, ...]
    params: np.ndarray
    transitions: tuple[Transition, ...]
    E: np.ndarray
    rms: np.ndarray
    limit: float
    preview: float
    step: float
    window: float

    @property
    def fails(self) -> np.ndarray:
        """Plants whose bound is at or above the limit: no law (of the model's kind) passes them."""
        return self.rms >= self.limit

    @property
    def n_fail(self) -> int:
        """How many plants have a bound at or above the limit."""
        return int(self.fails.sum())

    def rows(self) -> list[dict[str, Any]]:
        """One row per plant: seed, parameters, ``E`` per transition, the RMS bound [rad and deg], the verdict."""
        out = []
        for i, s in enumerate(self.seeds):
            row: dict[str, Any] = {"seed": int(s)}
            row.update({n: float(self.params[i, j]) for j, n in enumerate(self.param_names)})
            for j, tr in enumerate(self.transitions):
                row[f"E_{tr.start:g}"] = float(self.E[i, j])
            row["rms_bound"] = float(self.rms[i])
            row["rms_bound_deg"] = math.degrees(float(self.rms[i]))
            row["fails"] = bool(self.fails[i])
            out.append(row)
        return out

    def summary(self) -> dict[str, Any]:
        """The table's numbers."""
        from smric_cli.studies.criterion import rate_interval

        n = len(self.seeds)
        lo, hi = rate_interval(self.n_fail, n)
        return {"plants": n, "fail": self.n_fail, "share": self.n_fail / max(1, n), "share_lo": lo, "share_hi": hi,
                "median_deg": math.degrees(float(np.median(self.rms))) if n else math.nan,
                "max_deg": math.degrees(float(np.max(self.rms))) if n else math.nan,
                "limit_deg": math.degrees(self.limit), "preview": self.preview, "step": self.step,
                "window": self.window, "transitions": [t.start for t in self.transitions]}


def limit(cfg: Mapping[str, Any], seeds: Sequence[int], preview: float = 0.0, step: float = STEP,
          window: float = WINDOW, executor: Any = None, progress: Callable[[int], None] | None = None) -> LimitResult:
    """The azimuth bound of each plant ``seeds`` (module docstring), one executor task per plant.

    Parameters
    ----------
    cfg
        The CE 150 config (its reference, duration, ballast, ``[monte_carlo]`` and the bar's criterion).
    seeds
        The plants.
    preview, step, window
        [s] (:func:`transitions`).
    executor
        A :class:`smric_cli.executor.Executor` (default: this process); the result does not depend on it.
    progress
        Called with 1 as each plant is done.
    """
    from smric_cli.config import build_run
    from smric_cli.executor import SerialExecutor
    from smric_cli.studies.ce150 import bar_criterion
    from smric_cli.studies.criterion import plant_params

    trs, duration, onset = transitions(cfg, preview, window, step)
    seeds = tuple(int(s) for s in seeds)
    run = build_run(dict(cfg), "study")
    names = tuple(run.plant.params)
    P = plant_params(run, seeds, cfg)
    vc = P[:, names.index("v_coulomb")]
    if not (vc > 0).all():  # the kernel's Coulomb ramp (and its derivative) divide by it
        raise ConfigError(f"the limit study needs a Coulomb ramp > 0 on every plant (the model's sgn has no "
                          f"gradient), got {float(vc.min())}", "monte_carlo.ranges.v_coulomb")
    lim = float(bar_criterion(cfg).rms_max["psi"])
    tasks = [(s, {k: float(v) for k, v in zip(names, P[i])}, trs, float(step), duration, onset)
             for i, s in enumerate(seeds)]
    _warm()
    ex = executor or SerialExecutor()
    done: dict[int, PlantBound] = {}
    for i, res in ex.imap(plant_bound, tasks):
        done[i] = res
        if progress is not None:
            progress(1)
    E = np.array([done[i].E for i in range(len(seeds))], dtype=np.float64).reshape(len(seeds), len(trs))
    rms = np.array([done[i].rms for i in range(len(seeds))], dtype=np.float64)
    return LimitResult(seeds=seeds, param_names=names, params=P, transitions=trs, E=E, rms=rms, limit=lim,
                       preview=float(preview), step=float(step), window=float(window))


def _warm() -> None:
    """Compile the kernel in this process before its first plant (its compile is not counted as a plant's work)."""
    z = np.zeros(2)
    cost_grad(np.zeros(1), z, z, 0.01, 0.03, 0.03, 0.01, 0.0, 0.01, 0.25, 0.0, 0.004, 0.0, 0.0, 0.0)


# ------------------------------------------------------------------------------ table

def limit_markdown(res: LimitResult, worst: int = 10) -> str:
    """The Markdown table: counts at or above the limit (95 % interval), median and max, the worst plants."""
    s = res.summary()
    mode = f"preview {res.preview:g} s" if res.preview > 0 else "no preview"
    ts = ", ".join(f"{t.start:g}" for t in res.transitions)
    lim = s["limit_deg"]
    rows = [f"Azimuth bound ({mode}; step {res.step * 1e3:g} ms, windows of {res.window:g} s after the "
            f"transitions at {ts} s): the least RMS of ψ - ψ_ref after the onset any law could reach with "
            f"|u2| <= 1, as found by a local optimiser from two starts (an upper estimate of the least).", "",
            f"| plants | bound ≥ {lim:g}° | share (95 % interval) | median bound [deg] | max bound [deg] |",
            "|---|---|---|---|---|",
            f"| {s['plants']} | **{s['fail']}** | {100 * s['share']:.1f} % ({100 * s['share_lo']:.1f}-"
            f"{100 * s['share_hi']:.1f} %) | {s['median_deg']:.3f} | {s['max_deg']:.3f} |", ""]
    order = np.argsort(-res.rms, kind="stable")[:worst]
    j = {n: res.param_names.index(n) for n in ("T2", "b2", "I_psi")}
    rows += [f"Worst {len(order)}:", "", "| seed | T2 [s] | b2 [Nm] | I_psi [kg m²] | bound [deg] |",
             "|---|---|---|---|---|"]
    for i in order:
        mark = "**" if res.fails[i] else ""
        rows.append(f"| {res.seeds[i]} | {res.params[i, j['T2']]:.4f} | {res.params[i, j['b2']]:.5f} "
                    f"| {res.params[i, j['I_psi']]:.6f} | {mark}{math.degrees(res.rms[i]):.3f}{mark} |")
    return "\n".join(rows) + "\n"
