"""A pass criterion judged per plant through the batch engine: values, margins, verdicts, a smooth penalty.

A design passes on a plant when, for that plant's whole run,

* the run stays finite to the end;
* the plant never touches a stop: no integration substep, from ``t = 0``, ends with the plant's
  ``flags`` core set (:attr:`~smric_cli.sim.batch.BatchResult.flag_ticks`);
* the share of ticks from ``onset`` on which **any** input's unclipped command exceeds its limit is at
  most ``sat_max`` (:attr:`~smric_cli.sim.batch.BatchResult.sat_any`);
* per output, the RMS of ``y - r`` on the **true** output (the plant's state, not the measurement)
  over ``t >= onset`` is below ``rms_max[output]``.

Each criterion has a *value* and a *margin*: the margin is positive (or zero, for the stop and the
saturation share) when the criterion passes, and relative, so criteria of different units add up:
``(limit - value) / limit`` for the saturation share and the RMS errors, ``-substeps on a stop`` for
the stop, ``+1 / -1`` for finiteness.  :meth:`Evaluation.penalty` turns margins into the smooth
objective :mod:`smric_cli.tune` minimises.

Plant ``s`` is ``perturb(plant, 1, uncertainty, seed=s, nominal_first=False)`` under the config's
``[monte_carlo]`` names and ranges: one seed, one plant, so any seed range names the same plants
for every design, every worker and every run (common random numbers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from smric_cli.config import Run, build_run
from smric_cli.errors import ConfigError
from smric_cli.sim.batch import perturb, simulate_batch

#: Margins below this are treated as this (a far miss ranks like a miss by a factor of four).
MARGIN_FLOOR = -3.0


@dataclass(frozen=True)
class Criterion:
    """Limits of the pass criterion (module docstring).  ``rms_max`` maps an output name to its limit
    in the output's units; outputs not named are not judged."""

    onset: float
    sat_max: float
    rms_max: Mapping[str, float]
    #: Disturbance channels whose signal runs with its sign reversed on odd plant seeds (the CE 150's
    #: ballast: +20 % on even seeds, -20 % on odd ones).
    alternate: tuple[str, ...] = ()

    @property
    def names(self) -> tuple[str, ...]:
        """The criteria, in the order tables list them."""
        return ("finite", "stop", "saturated", *(f"rms_{k}" for k in self.rms_max))

    def check(self, outputs: Sequence[str], where: str = "criterion") -> None:
        """A ConfigError naming the key when a limit is not a positive number or an output is unknown."""
        if not (math.isfinite(self.onset) and self.onset >= 0):
            raise ConfigError(f"must be a number >= 0, got {self.onset}", f"{where}.onset")
        if not (0 <= self.sat_max <= 1):
            raise ConfigError(f"must be a share in [0, 1], got {self.sat_max}", f"{where}.sat_max")
        for k, v in self.rms_max.items():
            if k not in outputs:
                raise ConfigError(f"unknown output; known: {', '.join(outputs)}", f"{where}.rms_max.{k}")
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"must be a number > 0, got {v}", f"{where}.rms_max.{k}")


def criterion_from(table: Mapping[str, Any] | None, default: Criterion, where: str = "tune.criterion") -> Criterion:
    """``default`` with the keys of a ``[tune.criterion]``-like table applied (unknown keys refused)."""
    table = dict(table or {})
    unknown = set(table) - {"onset", "sat_max", "rms_max", "alternate"}
    if unknown:
        raise ConfigError(f"unknown key(s) {', '.join(sorted(unknown))}; known: alternate, onset, sat_max, "
                          "rms_max", where)
    alt = table.get("alternate", list(default.alternate))
    if not isinstance(alt, list) or not all(isinstance(a, str) for a in alt):
        raise ConfigError(f"expected a list of disturbance names, got {alt!r}", f"{where}.alternate")
    rms = table.get("rms_max", default.rms_max)
    if not isinstance(rms, Mapping):
        raise ConfigError(f"expected a table output = limit, got {rms!r}", f"{where}.rms_max")
    try:
        return Criterion(onset=float(table.get("onset", default.onset)),
                         sat_max=float(table.get("sat_max", default.sat_max)),
                         rms_max={str(k): float(v) for k, v in rms.items()}, alternate=tuple(alt))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"expected numbers ({exc})", where) from None


def plant_params(run: Run, seeds: Sequence[int], cfg: Mapping[str, Any],
                 overrides: Mapping[str, float] | None = None) -> np.ndarray:
    """One perturbed parameter vector per seed (module docstring), ``(len(seeds), n_params)``.

    ``overrides`` set parameters after the draw (e.g. ``T1 = T2 = 0.002``: the lags removed).
    """
    mc = dict(cfg.get("monte_carlo", {}))
    unc = float(mc.get("uncertainty", 0.3))
    names = mc.get("params")
    ranges = mc.get("ranges")
    rows = [perturb(run.plant, 1, unc, seed=int(s), names=names, nominal_first=False, ranges=ranges)[0]
            for s in seeds]
    P = np.array(rows, dtype=np.float64).reshape(len(rows), len(run.plant.params))
    keys = list(run.plant.params)
    for key, value in (overrides or {}).items():
        if key not in keys:
            raise ConfigError(f"unknown parameter; known: {', '.join(keys)}", f"plant.params.{key}")
        P[:, keys.index(key)] = float(value)
    return P


@dataclass
class Evaluation:
    """One design on plants ``seeds``: the criterion's values per plant (row ``i`` is plant ``seeds[i]``).

    Attributes
    ----------
    finite
        The run stayed finite to the end.
    stop
        Integration substeps (from t = 0) that ended on a stop.
    sat
        Share of ticks from the onset with any input's command clipped.
    rms
        ``(n, n_judged)`` RMS error of the judged outputs after the onset [output units] (NaN: non-finite).
    tv
        ``(n, nu)`` total variation of each applied input per second after the onset (chattering).
    """

    seeds: tuple[int, ...]
    criterion: Criterion
    outputs: tuple[str, ...]
    inputs: tuple[str, ...]
    params: np.ndarray
    param_names: tuple[str, ...]
    finite: np.ndarray
    stop: np.ndarray
    sat: np.ndarray
    rms: np.ndarray
    tv: np.ndarray
    extra: dict[str, Any] = field(default_factory=dict, repr=False)

    def values(self) -> dict[str, np.ndarray]:
        """Per criterion, each plant's value (finite as 1/0, stop in substeps, sat as a share, RMS)."""
        out = {"finite": self.finite.astype(float), "stop": self.stop.astype(float), "saturated": self.sat}
        for j, k in enumerate(self.criterion.rms_max):
            out[f"rms_{k}"] = self.rms[:, j]
        return out

    def margins(self) -> dict[str, np.ndarray]:
        """Per criterion, each plant's margin: >= 0 passes the stop and saturation, > 0 passes the rest."""
        c = self.criterion
        with np.errstate(invalid="ignore"):
            out = {"finite": np.where(self.finite, 1.0, -1.0), "stop": -self.stop.astype(float),
                   "saturated": np.where(self.finite, (c.sat_max - self.sat) / max(c.sat_max, 1e-12),
                                         MARGIN_FLOOR)}
            for j, (k, lim) in enumerate(c.rms_max.items()):
                out[f"rms_{k}"] = np.where(self.finite, (lim - self.rms[:, j]) / lim, MARGIN_FLOOR)
        return {k: np.maximum(np.nan_to_num(v, nan=MARGIN_FLOOR), MARGIN_FLOOR) for k, v in out.items()}

    @property
    def failures(self) -> dict[str, np.ndarray]:
        """Per criterion, which plants fail it (a plant may fail several)."""
        m = self.margins()
        return {k: (m[k] < 0) if k in ("stop", "saturated") else ~(m[k] > 0) for k in m}

    @property
    def passed(self) -> np.ndarray:
        fail = np.zeros(len(self.seeds), dtype=bool)
        for f in self.failures.values():
            fail |= f
        return ~fail

    @property
    def n_pass(self) -> int:
        return int(self.passed.sum())

    def penalty(self, temperature: float = 0.05) -> np.ndarray:
        """Per plant, the smooth pass penalty ``sum_c T softplus(-m_c / T)`` (tune's objective).

        Near zero for a plant that passes every criterion with a margin of a few ``T``, about ``-m``
        for a clear miss; a stop adds 1 plus the log of its substeps, a non-finite run 10.
        """
        m = self.margins()
        pen = np.zeros(len(self.seeds))
        for k, v in m.items():
            if k in ("finite", "stop"):
                continue
            pen += temperature * np.logaddexp(0.0, -v / temperature)
        pen += np.where(self.stop > 0, 1.0 + np.log1p(self.stop), 0.0)
        pen += np.where(self.finite, 0.0, 10.0)
        return pen

    def tracking(self) -> np.ndarray:
        """Per plant, the mean over the judged outputs of ``RMS / limit`` (capped at 4, NaN as 4)."""
        lims = np.array(list(self.criterion.rms_max.values()))
        r = np.nan_to_num(self.rms / lims, nan=1.0 - MARGIN_FLOOR)
        return np.minimum(r, 1.0 - MARGIN_FLOOR).mean(axis=1)

    def effort(self) -> np.ndarray:
        """Per plant, the summed total variation of the inputs per second (NaN as 0: already penalised)."""
        return np.nan_to_num(self.tv, nan=0.0).sum(axis=1)

    def rows(self) -> list[dict[str, Any]]:
        """One row per plant: seed, parameters, each criterion's value and margin, the verdict."""
        vals, marg, fail = self.values(), self.margins(), self.failures
        out = []
        for i, s in enumerate(self.seeds):
            row: dict[str, Any] = {"seed": int(s)}
            row.update({n: float(self.params[i, j]) for j, n in enumerate(self.param_names)})
            for k in vals:
                row[k] = float(vals[k][i])
                row[f"{k}_margin"] = float(marg[k][i])
                row[f"{k}_fails"] = bool(fail[k][i])
            for j, u in enumerate(self.inputs):
                row[f"tv_{u}"] = float(self.tv[i, j])
            row["pass"] = bool(self.passed[i])
            out.append(row)
        return out


def reversed_signal(spec: Any, where: str) -> Any:
    """The signal spec ``-spec``: a number negated, a list (a sum) term by term, a step's ``value`` and
    ``initial``, a sine's ``amplitude`` and ``offset``; a ConfigError for any other kind."""
    if isinstance(spec, bool) or spec is None:
        raise ConfigError(f"cannot reverse {spec!r}", where)
    if isinstance(spec, (int, float)):
        return -float(spec)
    if isinstance(spec, list):
        return [reversed_signal(s, f"{where}[{i}]") for i, s in enumerate(spec)]
    if isinstance(spec, Mapping) and spec.get("type") in ("step", "sine", "constant"):
        out = dict(spec)
        for k in ("value", "initial", "amplitude", "offset"):
            if k in out:
                out[k] = -float(out[k])
        return out
    raise ConfigError(f"cannot reverse the sign of {spec!r} (numbers, steps, sines and their sums can be)", where)


def with_reversed(cfg: Mapping[str, Any], channels: Sequence[str]) -> dict[str, Any]:
    """``cfg`` with the disturbances ``channels`` reversed in sign."""
    import copy

    out = copy.deepcopy(dict(cfg))
    dist = out.setdefault("disturbance", {})
    for ch in channels:
        if ch in dist:
            dist[ch] = reversed_signal(dist[ch], f"disturbance.{ch}")
    return out


def evaluate(cfg: Mapping[str, Any], seeds: Sequence[int], criterion: Criterion, origin: str = "study",
             param_overrides: Mapping[str, float] | None = None,
             progress: Callable[[int], None] | None = None) -> Evaluation:
    """``cfg`` (its controller, scenario, sensor) on plants ``seeds``, judged by ``criterion``.

    One batch run, or two when ``criterion.alternate`` names disturbances: the even seeds under ``cfg``,
    the odd ones with those disturbances reversed; the rows come back in the order of ``seeds``.
    ``progress(n)`` is called as each block of ``n`` plants is done (a progress bar's ``update``).
    """
    seeds = tuple(int(s) for s in seeds)
    if criterion.alternate:
        groups = [(tuple(i for i, s in enumerate(seeds) if s % 2 == 0), dict(cfg)),
                  (tuple(i for i, s in enumerate(seeds) if s % 2 == 1), with_reversed(cfg, criterion.alternate))]
    else:
        groups = [(tuple(range(len(seeds))), dict(cfg))]
    parts = [(_evaluate(c, tuple(seeds[i] for i in idx), criterion, origin, param_overrides, progress), idx)
             for idx, c in groups if idx]
    return _merged(seeds, criterion, parts)


def _evaluate(cfg: Mapping[str, Any], seeds: Sequence[int], criterion: Criterion, origin: str,
              param_overrides: Mapping[str, float] | None,
              progress: Callable[[int], None] | None = None) -> Evaluation:
    run = build_run(dict(cfg), origin)
    criterion.check(run.plant.outputs)
    P = plant_params(run, seeds, cfg, param_overrides)
    res = simulate_batch(run.plant, run.law, run.scenario, P, onset=criterion.onset,
                         residual_from=criterion.onset, sensor=run.sensor, progress=progress)
    return _judged(run, seeds, criterion, P, res, slice(0, len(seeds)))


def _judged(run: Run, seeds: Sequence[int], criterion: Criterion, P: np.ndarray, res: Any, rows: slice) -> Evaluation:
    """The :class:`Evaluation` of ``run`` from the batch result rows ``rows`` (plants ``seeds``, parameters ``P``)."""
    iy = [run.plant.outputs.index(k) for k in criterion.rms_max]
    finite = res.finite[rows]
    with np.errstate(invalid="ignore"):
        sat = np.where(finite, res.sat_any[rows], np.nan)
        rms = np.where(finite[:, None], res.rms[rows][:, iy], np.nan)
    return Evaluation(seeds=tuple(int(s) for s in seeds), criterion=criterion, outputs=tuple(run.plant.outputs),
                      inputs=tuple(run.plant.inputs), params=P, param_names=tuple(run.plant.params),
                      finite=finite.copy(), stop=res.flag_ticks[rows].copy(), sat=sat, rms=rms,
                      tv=res.tv_rate[rows].copy(), extra={"controller": run.law.name})


def _batch_key(run: Run, cfg: Mapping[str, Any]) -> Any:
    """What designs must share to be lanes of one batch: everything but the law's numbers and the
    sensor's parameters (the plants drawn, the scenario, the loop's structure, the reference preview
    that sets the batch's reference table)."""
    import json

    from smric_cli.sim.batch import record_kinds

    sc, sn = run.scenario, run.sensor
    return (run.plant.name, run.law.name, type(run.law.record), record_kinds(run.law.record), run.law.preview,
            sn.kind, sn.signature,
            sn.noise, sn.seed, sc.duration, sc.period, sc.substeps, sc.step, repr(tuple(sc.disturbances)),
            repr(tuple(sc.references)), np.asarray(sc.x0, dtype=np.float64).tobytes(),
            json.dumps([cfg.get("plant"), cfg.get("monte_carlo")], sort_keys=True, default=str))


def evaluate_many(cfgs: Sequence[Mapping[str, Any]], seeds: Sequence[int], criterion: Criterion,
                  origin: str = "study") -> list[Evaluation]:
    """:func:`evaluate` of each of ``cfgs`` on the same plants ``seeds``, with the same bits.

    Designs that differ only in the law's numbers (gains, typed options) and the sensor's parameters
    run as the lanes of one batch per disturbance sign (designs x plants, design-major), so that a
    tuning generation fills whole blocks and builds its tables once; any others run on their own.
    """
    seeds = tuple(int(s) for s in seeds)
    if criterion.alternate:
        groups = [(tuple(i for i, s in enumerate(seeds) if s % 2 == 0), lambda c: dict(c)),
                  (tuple(i for i, s in enumerate(seeds) if s % 2 == 1),
                   lambda c: with_reversed(c, criterion.alternate))]
    else:
        groups = [(tuple(range(len(seeds))), lambda c: dict(c))]
    parts: list[list[tuple[Evaluation, tuple[int, ...]]]] = [[] for _ in cfgs]
    for idx, transform in groups:
        if not idx:
            continue
        ss = tuple(seeds[i] for i in idx)
        cs = [transform(c) for c in cfgs]
        runs = [build_run(c, origin) for c in cs]
        by_key: dict[Any, list[int]] = {}
        for j, (run, c) in enumerate(zip(runs, cs)):
            by_key.setdefault(_batch_key(run, c), []).append(j)
        for members in by_key.values():
            first = runs[members[0]]
            criterion.check(first.plant.outputs)
            P = plant_params(first, ss, cs[members[0]])
            n = len(ss)
            res = simulate_batch(first.plant, first.law, first.scenario, np.tile(P, (len(members), 1)),
                                 onset=criterion.onset, residual_from=criterion.onset, sensor=first.sensor,
                                 variants=[(runs[j].law, runs[j].sensor) for j in members],
                                 variant_of=np.repeat(np.arange(len(members)), n))
            for v, j in enumerate(members):
                parts[j].append((_judged(runs[j], ss, criterion, P, res, slice(v * n, (v + 1) * n)), idx))
    return [_merged(seeds, criterion, p) for p in parts]


def _merged(seeds: tuple[int, ...], criterion: Criterion, parts: list[tuple[Evaluation, tuple[int, ...]]]) -> Evaluation:
    """The evaluations of one design on the seed groups, as one in the order of ``seeds``."""
    if len(parts) == 1:
        return parts[0][0]
    order = np.argsort(np.concatenate([np.asarray(idx) for _, idx in parts]), kind="stable")
    ev = pooled([p for p, _ in parts])
    take = lambda a: a[order]  # noqa: E731
    return Evaluation(seeds=seeds, criterion=criterion, outputs=ev.outputs, inputs=ev.inputs,
                      params=take(ev.params), param_names=ev.param_names, finite=take(ev.finite), stop=take(ev.stop),
                      sat=take(ev.sat), rms=take(ev.rms), tv=take(ev.tv), extra=ev.extra)


def rate_interval(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """The Clopper-Pearson (exact binomial) interval of a pass rate ``k / n`` at ``level``."""
    from scipy.stats import binomtest

    if n < 1:
        return (math.nan, math.nan)
    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=level, method="exact")
    return (float(ci.low), float(ci.high))


def summary(ev: Evaluation, label: str = "") -> dict[str, Any]:
    """Counts, the pass rate's 95 % interval, per-criterion failures and medians for a table row."""
    import numpy as _np

    f = ev.failures
    lo, hi = rate_interval(ev.n_pass, len(ev.seeds))
    out: dict[str, Any] = {"label": label or ev.extra.get("controller", ""), "plants": len(ev.seeds),
                           "pass": ev.n_pass, "rate": ev.n_pass / max(1, len(ev.seeds)), "rate_lo": lo, "rate_hi": hi,
                           **{f"fail_{k}": int(v.sum()) for k, v in f.items()}}
    with _np.errstate(invalid="ignore"):
        for j, k in enumerate(ev.criterion.rms_max):
            out[f"rms_{k}_median"] = float(_np.nanmedian(ev.rms[:, j])) if _np.isfinite(ev.rms[:, j]).any() else math.nan
        for j, u in enumerate(ev.inputs):
            out[f"tv_{u}_median"] = float(_np.nanmedian(ev.tv[:, j])) if _np.isfinite(ev.tv[:, j]).any() else math.nan
        out["sat_median"] = float(_np.nanmedian(ev.sat)) if _np.isfinite(ev.sat).any() else math.nan
    return out


def pooled(evs: Sequence[Evaluation]) -> Evaluation:
    """Several evaluations of one design on disjoint seed ranges as one (rows concatenated)."""
    first = evs[0]
    cat = lambda name: np.concatenate([getattr(e, name) for e in evs])  # noqa: E731
    return Evaluation(seeds=tuple(s for e in evs for s in e.seeds), criterion=first.criterion, outputs=first.outputs,
                      inputs=first.inputs, params=cat("params"), param_names=first.param_names, finite=cat("finite"),
                      stop=cat("stop"), sat=cat("sat"), rms=cat("rms"), tv=cat("tv"), extra=dict(first.extra))


def write_rows(rows: list[dict[str, Any]], path: Path) -> None:
    """Rows of equal keys to a CSV or Parquet file (by suffix), written whole then renamed into place."""
    import pyarrow as pa

    table = pa.Table.from_pylist(rows)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        pq.write_table(table, tmp)
    else:
        import pyarrow.csv as pcsv

        pcsv.write_csv(table, tmp)
    tmp.replace(path)
