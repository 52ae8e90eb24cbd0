"""The ``[tune]`` table: which law, the seed splits, the optimiser's settings, the objective's weights.

::

    [tune]
    controller = "smric"        # default: controller.name
    budget = 600                # candidate evaluations on the training plants (--budget)
    popsize = 16                # candidates per generation of the first CMA-ES run (IPOP doubles it)
    sigma0 = 0.25               # initial step size in the unit cube
    restarts = 3                # IPOP restarts at most (each with popsize * incpopsize)
    incpopsize = 2
    validate_every = 2          # generations between validations
    patience = 4                # validations without improvement before a run counts as stagnated
    duration = 40.0             # training horizon [s] (default: sim.duration); validation and test run the
                                # config's whole duration, and the design keeps it
    [tune.seeds]                # plant seed ranges "A:B" (seeds A..B-1), pairwise disjoint
    training = "10000:10032"
    validation = "20000:20064"
    test = "30000:30100"
    [tune.objective]            # J = mean over plants of  w_pass P + w_tracking E + w_effort TV
    temperature = 0.05
    pass = 1.0
    tracking = 0.1
    effort = 0.0
    [tune.cma]                  # any pycma option: tolfun, tolx, tolstagnation, tolflatfitness, ...
    [tune.criterion]            # the pass criterion (default: the plant's study bar)
    [tune.space]                # smric_cli.tune.space
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from smric_cli.errors import ConfigError
from smric_cli.studies.criterion import Criterion, criterion_from

KEYS = {"controller", "budget", "popsize", "sigma0", "restarts", "incpopsize", "validate_every", "patience",
        "duration", "seeds", "objective", "cma", "criterion", "space", "optimizer"}
OBJECTIVE_KEYS = {"temperature", "pass", "tracking", "effort"}
SPLITS = ("training", "validation", "test")


@dataclass(frozen=True)
class Weights:
    """The objective's weights (``[tune.objective]``)."""

    temperature: float = 0.05
    pass_: float = 1.0
    tracking: float = 0.1
    effort: float = 0.0


@dataclass(frozen=True)
class Settings:
    """A checked ``[tune]`` table (module docstring)."""

    controller: str
    budget: int
    popsize: int
    sigma0: float
    restarts: int
    incpopsize: int
    validate_every: int
    patience: int
    seeds: Mapping[str, tuple[int, ...]]
    weights: Weights
    cma: Mapping[str, Any]
    criterion: Criterion
    optimizer: str = "cma"
    duration: float | None = None  #: the training horizon [s]; None: the config's sim.duration
    seed_text: Mapping[str, str] = field(default_factory=dict)


def _int(table: Mapping[str, Any], key: str, default: int, lo: int, where: str) -> int:
    v = table.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or v != int(v) or v < lo:
        raise ConfigError(f"must be an integer >= {lo}, got {v!r}", f"{where}.{key}")
    return int(v)


def _float(table: Mapping[str, Any], key: str, default: float, where: str, positive: bool = False) -> float:
    v = table.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or (positive and v == 0):
        raise ConfigError(f"must be a number {'> 0' if positive else '>= 0'}, got {v!r}", f"{where}.{key}")
    return float(v)


def parse_settings(cfg: Mapping[str, Any], default_criterion: Criterion, controller: str | None = None,
                   budget: int | None = None, where: str = "tune") -> Settings:
    """Check the ``[tune]`` table of ``cfg`` (flags override it); a ConfigError naming the key."""
    from smric_cli.studies.ce150 import parse_seeds

    table = dict(cfg.get("tune") or {})
    extra = set(table) - KEYS
    if extra:
        raise ConfigError(f"unknown key(s) {', '.join(sorted(extra))}; known: {', '.join(sorted(KEYS))}", where)
    name = controller or table.get("controller") or (cfg.get("controller") or {}).get("name")
    if not name:
        raise ConfigError("no law to tune: give --controller or tune.controller", "--controller")
    if budget is not None:
        if budget < 1:
            raise ConfigError(f"must be >= 1 candidate evaluation, got {budget}", "--budget")
        table["budget"] = budget
    seeds_t = table.get("seeds")
    if not isinstance(seeds_t, Mapping) or set(seeds_t) != set(SPLITS):
        raise ConfigError(f"needs the three seed ranges {', '.join(SPLITS)} (\"A:B\": seeds A..B-1)", f"{where}.seeds")
    seeds = {k: parse_seeds(str(seeds_t[k]), f"{where}.seeds.{k}") for k in SPLITS}
    for i, a in enumerate(SPLITS):
        for b in SPLITS[i + 1:]:
            both = set(seeds[a]) & set(seeds[b])
            if both:
                raise ConfigError(f"{a} and {b} overlap ({len(both)} seeds, e.g. {min(both)}): the splits must be "
                                  "disjoint", f"{where}.seeds.{b}")
    obj = dict(table.get("objective") or {})
    if set(obj) - OBJECTIVE_KEYS:
        raise ConfigError(f"unknown key(s) {', '.join(sorted(set(obj) - OBJECTIVE_KEYS))}; known: "
                          f"{', '.join(sorted(OBJECTIVE_KEYS))}", f"{where}.objective")
    ow = f"{where}.objective"
    weights = Weights(temperature=_float(obj, "temperature", 0.05, ow, positive=True),
                      pass_=_float(obj, "pass", 1.0, ow), tracking=_float(obj, "tracking", 0.1, ow),
                      effort=_float(obj, "effort", 0.0, ow))
    cma_opts = dict(table.get("cma") or {})
    if cma_opts:
        import cma

        known = cma.CMAOptions()
        for k in cma_opts:
            if k not in known:
                raise ConfigError("not a pycma option (see python -c 'import cma; cma.CMAOptions(\"tol\")')",
                                  f"{where}.cma.{k}")
    crit = criterion_from(table.get("criterion"), default_criterion, f"{where}.criterion")
    duration = None
    if "duration" in table:
        full = float((cfg.get("sim") or {}).get("duration", float("inf")))
        duration = _float(table, "duration", 0.0, where, positive=True)
        onset = crit.onset
        if not onset < duration <= full:
            raise ConfigError(f"the training horizon must lie in ({onset:g}, {full:g}] s (after the criterion's "
                              f"{onset:g} s warm-up, at most sim.duration), got {duration:g}", f"{where}.duration")
    optimizer = table.get("optimizer", "cma")
    if optimizer not in ("cma", "random"):
        raise ConfigError(f"must be 'cma' or 'random', got {optimizer!r}", f"{where}.optimizer")
    return Settings(controller=str(name), budget=_int(table, "budget", 600, 1, where),
                    popsize=_int(table, "popsize", 16, 2, where),
                    sigma0=_float(table, "sigma0", 0.25, where, positive=True),
                    restarts=_int(table, "restarts", 3, 0, where), incpopsize=_int(table, "incpopsize", 2, 1, where),
                    validate_every=_int(table, "validate_every", 2, 1, where),
                    patience=_int(table, "patience", 4, 1, where), seeds=seeds, weights=weights, cma=cma_opts,
                    criterion=crit,
                    optimizer=str(optimizer), duration=duration, seed_text={k: str(seeds_t[k]) for k in SPLITS})
