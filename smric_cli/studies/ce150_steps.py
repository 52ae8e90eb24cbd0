"""The CE 150 study's traces and step metrics: the printed design, Fig. 5/6's comparison, the Q sweep.

Single logged runs come from :func:`smric_cli.sim.engine.simulate` with the run's sensor; pass counts
from :func:`smric_cli.studies.ce150.bar`.  Tables and figures are :mod:`smric_cli.studies.ce150_render`'s.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from smric_plants.ce150.dynamics import SIN_FLOOR
from smric_cli.config import build_run
from smric_cli.studies.ce150 import BAR, ONSET, bar, plant_params, study_config, with_gains, with_wind, without_ballast
from smric_cli.studies.criterion import with_reversed


# ------------------------------------------------------------------------------ traces

#: Lags removed: both motor time constants at 2 ms (the plant keeps its structure).
NO_LAGS = {"T1": 0.002, "T2": 0.002}


def first_stop(resp: Any) -> float | None:
    """Time [s] of the first tick on a stop in a :class:`~smric_cli.sim.engine.SimResponse` (None: never)."""
    p = resp.plant.kernel_params(resp.scenario.params)
    th = resp.x[:, 0]
    ps = resp.x[:, 2]
    hit = (th <= p.theta_min) | (th >= p.theta_max) | (np.abs(ps) >= p.psi_max)
    return float(resp.t[np.argmax(hit)]) if hit.any() else None


def trace(cfg: Mapping[str, Any], params: Mapping[str, float] | None = None, vector: np.ndarray | None = None,
          origin: str = "study") -> Any:
    """One logged run of ``cfg`` (its sensor) on the nominal plant with ``params`` overrides, or on ``vector``."""
    from dataclasses import replace

    from smric_cli.sim.engine import simulate

    c = copy.deepcopy(dict(cfg))
    if params:
        c.setdefault("plant", {}).setdefault("params", {}).update({k: float(v) for k, v in params.items()})
    run = build_run(c, origin)
    scen = run.scenario if vector is None else replace(run.scenario, params=np.asarray(vector, dtype=np.float64))
    return simulate(run.plant, run.law, scen, sensor=run.sensor)


@dataclass
class PrintedCase:
    """One run of the printed design: its label, first stop, RMS errors and saturated share after 5 s."""

    label: str
    eta2: float
    lags: bool
    wind_nm: float
    first_stop: float | None
    rms_deg: tuple[float, float]
    sat: float
    resp: Any = field(default=None, repr=False)


def _trace_metrics(resp: Any, onset: float = ONSET) -> tuple[tuple[float, float], float]:
    keep = resp.t >= onset
    e = resp.y[keep] - resp.ref[keep][:, :2]
    rms = tuple(float(v) for v in np.degrees(np.sqrt(np.mean(e ** 2, axis=0))))
    clipped = np.any(np.abs(resp.u_cmd[keep][:, :2]) > 1.0, axis=1)
    return (rms[0], rms[1]), float(np.mean(clipped))


def printed(cfg: Mapping[str, Any], eta2s: Sequence[float] = (6.0, 10.0),
            winds: Sequence[float] = (0.0, 0.002)) -> list[PrintedCase]:
    """The printed design on the nominal plant with and without the motor lags (:data:`NO_LAGS`)."""
    out = []
    name = cfg.get("controller", {}).get("name", "smric")
    for eta2 in eta2s:
        for lags in (True, False):
            for a in winds:
                c = with_wind(with_gains(cfg, name, {"eta2_theta": eta2, "eta2_psi": eta2}), a)
                resp = trace(c, None if lags else NO_LAGS)
                rms, sat = _trace_metrics(resp)
                label = f"eta2 = {eta2:g}, {'lags' if lags else 'lags removed'}, A = {a * 1e3:g} mNm"
                out.append(PrintedCase(label=label, eta2=eta2, lags=lags, wind_nm=a, first_stop=first_stop(resp),
                                       rms_deg=rms, sat=sat, resp=resp))
    return out


# ------------------------------------------------------------------------------ step metrics

#: Transitions the step metrics use: elevation at 11..51 s, azimuth at 16..46 s (the first ones start
#: from hover, not from a previous level, and are left out).
STEP_STARTS = {0: (11.0, 21.0, 31.0, 41.0, 51.0), 1: (16.0, 31.0, 46.0)}
STEP_WINDOW = {0: 10.0, 1: 15.0}  #: time to the next transition [s]
METRICS = ("rise", "settling", "overshoot", "sse", "rms")


def step_metrics(resp: Any, axis: int) -> dict[str, float]:
    """Per-transition medians of one axis of a logged run of the tracking reference.

    For a transition starting at ``t0`` from level ``a`` to ``b`` (step ``d = b - a``), on the true
    angle ``y`` until the next transition: **rise** = time from 10 % to 90 % of ``d`` [s];
    **settling** = time from ``t0`` after which ``|y - b|`` stays within 2 % of ``|d|`` [s] (the
    window length, 10 s or 15 s, when it never does: censored); **overshoot** = ``max((y - b)/d, 0)``
    in %; **sse** = mean ``|y - b|`` over the window's last 2 s [deg]; **rms** = RMS error after 5 s [deg].
    A run that ended early gives NaN.
    """
    nan = {k: math.nan for k in METRICS}
    if not resp.completed:
        return nan
    t = resp.t
    y = resp.y[:, axis]
    r = resp.ref[:, axis]
    per: dict[str, list[float]] = {k: [] for k in METRICS[:-1]}
    win = STEP_WINDOW[axis]
    for t0 in STEP_STARTS[axis]:
        i0 = int(np.searchsorted(t, t0 - 1e-9))
        i1 = int(np.searchsorted(t, t0 + win - 1e-9))
        if i1 >= len(t) or i0 < 1:
            continue
        a, b = r[i0 - 1], r[i1 - 1]
        d = b - a
        yy = (y[i0:i1] - a) / d   # 0 -> 1 for the ideal response
        tt = t[i0:i1] - t0
        k10 = np.argmax(yy >= 0.1) if np.any(yy >= 0.1) else None
        k90 = np.argmax(yy >= 0.9) if np.any(yy >= 0.9) else None
        per["rise"].append(float(tt[k90] - tt[k10]) if k10 is not None and k90 is not None else win)
        out = np.abs(yy - 1.0) > 0.02
        per["settling"].append(float(tt[np.nonzero(out)[0][-1]] + (t[1] - t[0])) if out.any() else 0.0)
        per["overshoot"].append(float(max(np.max(yy) - 1.0, 0.0) * 100.0))
        tail = tt >= win - 2.0
        per["sse"].append(float(np.degrees(np.mean(np.abs(y[i0:i1][tail] - b)))))
    out_m = {k: float(np.median(v)) if v else math.nan for k, v in per.items()}
    keep = t >= ONSET
    out_m["rms"] = float(np.degrees(np.sqrt(np.mean((y[keep] - r[keep]) ** 2))))
    return out_m


@dataclass
class StepTable:
    """Step metrics of one configuration on a set of plants: ``values[axis][metric]`` is one value per plant."""

    label: str
    seeds: tuple[int, ...]
    values: dict[int, dict[str, np.ndarray]]
    n_pass: int

    def cell(self, axis: int, metric: str) -> str:
        v = self.values[axis][metric]
        v = v[np.isfinite(v)]
        if not v.size:
            return "n/a"
        q1, med, q3 = np.percentile(v, [25, 50, 75])
        return f"{med:.3g} [{q1:.3g}, {q3:.3g}]"


def step_table(cfg: Mapping[str, Any], seeds: Sequence[int], label: str, with_pass: bool = True) -> StepTable:
    """Step metrics from single logged runs (:func:`trace`, the config's sensor) of plants ``seeds``,
    and the pass count of the same plants from the batch (:func:`bar`; -1 without ``with_pass``)."""
    run = build_run(dict(cfg), "study")
    P = plant_params(run, seeds, cfg)
    flipped = with_reversed(cfg, BAR.alternate)  # the bar's odd plants: the ballast reversed
    vals: dict[int, dict[str, list[float]]] = {0: {k: [] for k in METRICS}, 1: {k: [] for k in METRICS}}
    for s, row in zip(seeds, P):
        resp = trace(cfg if int(s) % 2 == 0 else flipped, vector=row)
        for axis in (0, 1):
            for k, v in step_metrics(resp, axis).items():
                vals[axis][k].append(v)
    arr = {a: {k: np.array(v) for k, v in d.items()} for a, d in vals.items()}
    return StepTable(label=label, seeds=tuple(seeds), values=arr, n_pass=bar(cfg, seeds).n_pass if with_pass else -1)


# ------------------------------------------------------------------------------ Q-filter equivalence

def q_filter(w: np.ndarray | float, T: float) -> np.ndarray:
    """``Q(jw) = (3Ts+1)/(3(Ts)^3 + 3(Ts)^2 + 3Ts + 1)`` of the lead RIC (SPEC §4) at ``s = jw``."""
    s = 1j * np.asarray(w, dtype=float) * T
    return (3 * s + 1) / (3 * s ** 3 + 3 * s ** 2 + 3 * s + 1)


def lead_phase_deg(w: np.ndarray | float, T: float) -> np.ndarray:
    """Phase [deg] of the lead ``K(s) = K_L (3Ts+1)/(Ts+1)``: ``atan(3wT) - atan(wT)``, 30 deg at ``1/(T sqrt 3)``."""
    wT = np.asarray(w, dtype=float) * T
    return np.degrees(np.arctan(3 * wT) - np.arctan(wT))


def _fundamental(t: np.ndarray, x: np.ndarray, w: float) -> complex:
    """Least-squares phasor ``c`` of ``x ~ Re(c e^{jwt}) + offset`` (with a linear drift term)."""
    A = np.column_stack([np.cos(w * t), -np.sin(w * t), np.ones_like(t), t - t.mean()])
    coef = np.linalg.lstsq(A, x, rcond=None)[0]
    return complex(coef[0], coef[1])


#: The Q sweep's frequencies [rad/s] for the elevation (the azimuth is driven at 1.1 w); the printed
#: T = 2.5 s puts the lead's maximum at 1/(T sqrt 3) = 0.231 rad/s.
Q_FREQS = (0.1, 0.2, 0.2309, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0, 3.0, 5.0)


@dataclass
class QPoint:
    """One frequency of the sweep, per axis: measured ``dhat/d`` and ``-dhat/I`` phasors and the theory."""

    axis: int
    w: float
    T: float
    measured: complex   #: tau_dis_hat / d (command side)
    lead: complex       #: -tau_dis_hat / I, with I the RIC's integral of sigma: phase of K(jw)
    amp_d: float        #: |d| [Nm] of the fundamental

    @property
    def theory(self) -> complex:
        return complex(q_filter(self.w, self.T))


def q_sweep(cfg: Mapping[str, Any], freqs: Sequence[float] = Q_FREQS, amp: tuple[float, float] = (0.002, 0.001),
            periods: int = 3) -> list[QPoint]:
    """Drive the closed loop at hover with ``amp_i sin(w_i t)`` torques and fit the estimate's response.

    ``cfg`` is the printed design (the lead RIC with ``T = diag(2.5, 1.5)``), here with ``eta2 = 0`` (so
    the estimate is the RIC alone), the nominal terms on, and the lags removed (:data:`NO_LAGS`); the
    reference is hover.  The lumped disturbance is taken on the command side,
    ``d = tau_cmd - a_n q'' - tau_nom``: ``tau_cmd`` is the torque the law commands (the applied
    ``u``'s nominal rotor torque, less the reaction feed-forward on the tail), ``q''`` the true
    acceleration, ``tau_nom`` the law's own nominal terms from its measurement.  With that ``d`` the
    loop algebra gives ``tau_dis_hat = Q d`` exactly for an ideal differentiator.  The phasors are
    fitted over the last ``periods`` whole periods of each axis's frequency.
    """
    from smric_plants.ce150.params import NOMINAL as n
    from smric_cli.controllers.ce150 import STATES

    name = cfg.get("controller", {}).get("name", "smric")
    base = with_gains(cfg, name, {"eta2_theta": 0.0, "eta2_psi": 0.0}, {"nominal": True})
    base.setdefault("reference", {}).update({"theta": math.pi / 2, "psi": 0.0})
    out: list[QPoint] = []
    for w in freqs:
        ws = (float(w), 1.1 * float(w))
        c = copy.deepcopy(base)
        c["disturbance"] = {"w_theta": {"type": "sine", "amplitude": amp[0], "omega": ws[0]},
                            "w_psi": {"type": "sine", "amplitude": amp[1], "omega": ws[1]}, "w_g": 0.0}
        c.setdefault("sim", {})["duration"] = max(40.0, (periods + 5) * 2 * math.pi / ws[1])
        resp = trace(c, NO_LAGS)
        run_law = resp.law
        t = resp.t
        m = resp.m
        xc = resp.xc
        u = resp.u
        diag = resp.diag
        th_dd = np.gradient(resp.x[:, 1], t)
        ps_dd = np.gradient(resp.x[:, 3], t)
        w1 = xc[:, STATES.index("omega1_hat")]
        zr = xc[:, STATES.index("zr_hat")]
        s, co = np.sin(m[:, 0]), np.cos(m[:, 0])
        tau1 = n.a1 * u[:, 0] * np.abs(u[:, 0]) + n.b1 * u[:, 0]
        tau2 = n.a2 * u[:, 1] * np.abs(u[:, 1]) + n.b2 * u[:, 1] - n.K_r * ((1 - n.T0r / n.Tpr) * zr
                                                                             + n.T0r / n.Tpr * np.clip(u[:, 0], -1, 1))
        nom1 = n.B_theta * m[:, 2] + n.tau_g * s + n.K_G * m[:, 3] * w1 * co - n.a_theta * m[:, 3] ** 2 * s * co
        nom2 = n.B_psi * m[:, 3]
        d = (tau1 - n.a_theta * th_dd - nom1, tau2 - n.I_psi * np.maximum(s, SIN_FLOOR) * ps_dd - nom2)
        Ts = (run_law.gains["T_theta"], run_law.gains["T_psi"])
        for axis in (0, 1):
            per = 2 * math.pi / ws[axis]
            keep = t >= t[-1] - periods * per
            dh = diag[keep, run_law.diagnostics.index(f"dhat{axis + 1}")]
            integ = xc[keep, STATES.index(f"est{axis + 1}_a")]
            cd = _fundamental(t[keep], d[axis][keep], ws[axis])
            ch = _fundamental(t[keep], dh, ws[axis])
            ci = _fundamental(t[keep], integ, ws[axis])
            out.append(QPoint(axis=axis, w=ws[axis], T=float(Ts[axis]), measured=ch / cd, lead=-ch / ci,
                              amp_d=abs(cd)))
    return out


# ------------------------------------------------------------------------------ comparison (Fig. 5/6)

LAWS = ("smric", "ric-ismc", "ndob-ismc")
def nominal(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """``cfg`` on the nominal plant: no uncertainty, no Coulomb friction drawn, no wind, no ballast."""
    out = with_wind(without_ballast(cfg), 0.0)
    out["monte_carlo"] = {**dict(out.get("monte_carlo", {})), "uncertainty": 0.0, "ranges": {}}
    return out


CONDITIONS = {"nominal": nominal, "uncertainty": lambda c: with_wind(without_ballast(c), 0.0), "bar": lambda c: c}


def beta_variant(smric_cfg: Mapping[str, Any], ndob_cfg: Mapping[str, Any], factor: float = 0.7) -> dict[str, Any]:
    """I-SMRIC with its switching gains set to ``factor`` times NDOB-ISMC's (``beta`` = eta2)."""
    g = build_run(dict(ndob_cfg), "study", "ndob-ismc").law.gains
    return with_gains(smric_cfg, "smric", {"eta2_theta": factor * g["eta2_theta"], "eta2_psi": factor * g["eta2_psi"]})


# ------------------------------------------------------------------------------ the paper's claims

#: The Fig. 5/6 claims: (metric, the I-SMRIC column, the competitor's column).  "Lower is better" for each.
CLAIMS = (("rise", "I-SMRIC", "RIC-ISMC"), ("rise", "I-SMRIC", "NDOB-ISMC (β)"),
          ("settling", "I-SMRIC", "RIC-ISMC"), ("settling", "I-SMRIC", "NDOB-ISMC (β)"),
          ("overshoot", "I-SMRIC", "RIC-ISMC"), ("overshoot", "I-SMRIC", "NDOB-ISMC (β)"),
          ("sse", "I-SMRIC (0.7 β)", "NDOB-ISMC (β)"))


@dataclass
class Verdict:
    """One claim on one axis under one condition: the two medians and whether I-SMRIC's is lower."""

    condition: str
    metric: str
    axis: int
    ours: str
    theirs: str
    ours_median: float
    theirs_median: float

    @property
    def holds(self) -> bool:
        return bool(self.ours_median < self.theirs_median)


def verdicts(groups: Mapping[str, Sequence[StepTable]]) -> list[Verdict]:
    """Every claim of :data:`CLAIMS` on both axes under every condition of ``groups`` (medians over plants)."""
    out = []
    for cond, tables in groups.items():
        by = {t.label: t for t in tables}
        for metric, ours, theirs in CLAIMS:
            for axis in (0, 1):
                a = by[ours].values[axis][metric]
                b = by[theirs].values[axis][metric]
                out.append(Verdict(cond, metric, axis, ours, theirs, float(np.nanmedian(a)), float(np.nanmedian(b))))
    return out


def comparison_configs(smric: str = "ce150-tuned-smric", ric: str = "ce150-ric-ismc",
                       ndob: str = "ce150-ndob-ismc") -> dict[str, dict[str, Any]]:
    """The four columns of Fig. 5/6: the three equally tuned laws and I-SMRIC at 0.7 times NDOB's beta."""
    cfgs = {"I-SMRIC": study_config(smric)[0], "RIC-ISMC": study_config(ric)[0],
            "NDOB-ISMC (β)": study_config(ndob)[0]}
    cfgs["I-SMRIC (0.7 β)"] = beta_variant(cfgs["I-SMRIC"], cfgs["NDOB-ISMC (β)"])
    return cfgs


def compare(cfgs: Mapping[str, Mapping[str, Any]], seeds: Sequence[int],
            conditions: Sequence[str] = tuple(CONDITIONS), with_pass: bool = True) -> dict[str, list[StepTable]]:
    """Step tables of every config under every condition of :data:`CONDITIONS` on plants ``seeds``
    (the nominal condition: the one nominal plant)."""
    return compare_many([cfgs], seeds, conditions, with_pass)[0]


def step_table_task(task: tuple[Mapping[str, Any], tuple[int, ...], str, bool]) -> StepTable:
    """:func:`step_table` of one ``(config, seeds, label, with_pass)`` (module-level: executors pickle it)."""
    return step_table(*task)


def compare_many(designs: Sequence[Mapping[str, Mapping[str, Any]]], seeds: Sequence[int],
                 conditions: Sequence[str] = tuple(CONDITIONS), with_pass: bool = True,
                 executor: Any = None) -> list[dict[str, list[StepTable]]]:
    """:func:`compare` of each set of configs in ``designs`` (one per tuning seed), every step table one
    task of ``executor`` (default: this process); a table depends on its task alone, so the result is the
    same wherever it ran."""
    from smric_cli.executor import SerialExecutor

    keys = [(k, cond, label) for k, cfgs in enumerate(designs) for cond in conditions for label in cfgs]
    tasks = [(CONDITIONS[cond](designs[k][label]), (0,) if cond == "nominal" else tuple(seeds), label, with_pass)
             for k, cond, label in keys]
    done = dict((executor or SerialExecutor()).imap(step_table_task, tasks))
    out: list[dict[str, list[StepTable]]] = [{cond: [] for cond in conditions} for _ in designs]
    for i, (k, cond, _) in enumerate(keys):
        out[k][cond].append(done[i])
    return out


# ------------------------------------------------------------------------------ claims decided over tuning seeds

def paired_interval(ours: np.ndarray, theirs: np.ndarray, n_boot: int = 2000, level: float = 0.95,
                    seed: int = 0) -> tuple[float, float, float]:
    """Median of the per-plant differences ``ours - theirs`` and its percentile-bootstrap interval.

    Plants where either value is not finite are left out; the resampling is over plants (pairs kept),
    from a seeded generator, so the interval is reproducible.
    """
    d = np.asarray(ours, dtype=float) - np.asarray(theirs, dtype=float)
    d = d[np.isfinite(d)]
    if d.size == 0:
        return (float("nan"), float("nan"), float("nan"))
    rng = np.random.default_rng(seed)
    boots = np.median(d[rng.integers(0, d.size, size=(n_boot, d.size))], axis=1)
    a = (1.0 - level) / 2.0
    return (float(np.median(d)), float(np.quantile(boots, a)), float(np.quantile(boots, 1.0 - a)))


@dataclass
class Claim:
    """One claim ("lower for I-SMRIC") on one axis under one condition, over tuning seeds.

    ``per_seed[k]`` is (median difference ours - theirs, interval low, interval high) on the test plants
    for the designs of tuning seed ``k``.  **holds** when every seed's interval lies below zero, **does
    not hold** when every seed's lies above, else **undecided**.
    """

    condition: str
    metric: str
    axis: int
    ours: str
    theirs: str
    per_seed: list[tuple[float, float, float]]

    @property
    def verdict(self) -> str:
        if self.per_seed and all(hi < 0 for _, _, hi in self.per_seed):
            return "holds"
        if self.per_seed and all(lo > 0 for _, lo, _ in self.per_seed):
            return "does not hold"
        return "undecided"


def claims(by_seed: Sequence[Mapping[str, Sequence[StepTable]]]) -> list[Claim]:
    """Every claim of :data:`CLAIMS` on both axes under every condition, over the tuning seeds' tables."""
    out = []
    for cond in by_seed[0]:
        for metric, ours, theirs in CLAIMS:
            for axis in (0, 1):
                per = []
                for groups in by_seed:
                    by = {t.label: t for t in groups[cond]}
                    per.append(paired_interval(by[ours].values[axis][metric], by[theirs].values[axis][metric]))
                out.append(Claim(cond, metric, axis, ours, theirs, per))
    return out
