"""Run configs: TOML files (or shipped ones, by name), overrides, validation, and building a run.

Layout of a run config (see ``configs/example.toml``)::

    seed = 0       seeds the Monte Carlo perturbations and the sensor noise where they have no seed
    [plant]        name, x0, [plant.params] overrides of nominal parameters
    [controller]   name (the default controller), period [s]
    [controllers.<name>.gains] / [controllers.<name>.options]   per controller
    [sim]          duration [s], substeps (RK4 steps per controller period)
    [disturbance]  one signal spec per plant disturbance (see smric_cli.signals)
    [reference]    one signal spec per plant output
    [report]       onset, residual_from [s], settle_band, sigma_tol
    [monte_carlo]  n, uncertainty, seed, params (names to perturb; default all),
                   ranges (name = [lo, hi]: drawn U(lo, hi) instead, e.g. Coulomb friction),
                   vector_math ("auto", true, false: the plants' sines from libmvec or libm)
    [sensor]       kind ("ideal" | "encoders"), counts_per_rev, noise [rad], delay [ticks],
                   differentiator ("filtered" | "ideal"), tau_d [s], seed (see smric_cli.sensors)
"""

from __future__ import annotations

import copy
import re
import tomllib
from contextvars import ContextVar
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from smric_plants.base import Plant
from smric_cli import registry
from smric_cli.controllers.base import ControlLaw, ControllerSpec
from smric_cli.errors import ConfigError, UnknownNameError
from smric_cli.sensors import SensorModel, build_sensor
from smric_cli.signals import parse_signal
from smric_cli.sim.engine import Scenario, check_table_size
from smric_cli.validate import number, whole

_SECTIONS: dict[str, set[str] | None] = {
    "seed": None, "plant": {"name", "x0", "params"}, "controller": {"name", "period"},
    "controllers": None, "sim": {"duration", "substeps"}, "disturbance": None, "reference": None,
    "report": {"onset", "residual_from", "settle_band", "sigma_tol"},
    "monte_carlo": {"n", "uncertainty", "seed", "params", "ranges", "vector_math"}, "check": None,
    "description": None, "origin": None, "sensor": None, "transport": None, "loop": None, "safety": None,
    "rt": None, "tune": None,  # [tune]: smric tune's search space and splits (checked by smric_cli.tune)
}


class Origin(str):
    """Where a run's settings came from: the config's label, and the flag that set each overridden key.

    It *is* the label (``configs/example.toml``, a path, ``--plant foo``), so every message built as
    ``f"{origin}:{key}"`` reads as before; :meth:`place` and :func:`relabel` turn such a place into
    what the user typed: ``--duration`` for a value from a flag, ``--set sim.duration`` for one from
    ``--set``, the file and key for one from the file.

    Parameters
    ----------
    label
        The config's label.
    sources
        Dotted key -> the flag that set it (``"sim.duration": "--duration"``).
    """

    sources: dict[str, str]

    def __new__(cls, label: str, sources: Mapping[str, str] | None = None) -> "Origin":
        self = super().__new__(cls, label)
        self.sources = dict(sources or {})
        return self

    def __reduce__(self) -> tuple[Any, ...]:
        return (Origin, (str(self), self.sources))

    def place(self, key: str) -> str:
        """Where the value at dotted ``key`` (``disturbance.w1.seed``, ``x0[1]``) came from, as typed."""
        parts = re.sub(r"\[\d+\]", "", key).split(".")
        for i in range(len(parts), 0, -1):
            label = self.sources.get(".".join(parts[:i]))
            if label:
                rest = key.split(".", i)[i] if key.count(".") >= i else ""
                return f"{label} (at {rest})" if rest else label
        norm = ".".join(parts)
        below = sorted({v for k, v in self.sources.items() if k.startswith(norm + ".")})
        return f"{self}:{key}" + (f" (with {', '.join(below)})" if below else "")

    def activate(self) -> "Origin":
        """Make this the origin :func:`relabel` reads (one per command invocation)."""
        _ACTIVE.set(self)
        return self


_ACTIVE: ContextVar[Origin | None] = ContextVar("smric_config_origin", default=None)


def relabel(exc: ConfigError) -> ConfigError:
    """``exc`` with its place as the user typed it, by the active :class:`Origin` (else ``exc`` itself).

    Every module names a config value's place as ``f"{origin}:{key}"``; this is the one place that knows
    which of those keys a flag or ``--set`` gave, so no module has to.
    """
    origin = _ACTIVE.get()
    where = exc.where or ""
    if origin is None:
        return exc
    if where.startswith(f"{origin}:"):
        key = where[len(origin) + 1:]
    elif re.split(r"[.\[]", where)[0] in _SECTIONS:  # a bare key of a section ("rt.spin"): the same config's
        key = where
    else:
        return exc
    new = origin.place(key)
    return exc if new == where else ConfigError(exc.message, new)


def shipped_configs() -> list[str]:
    """Names of the configs installed with smric (``configs/*.toml``)."""
    return sorted(p.name[:-5] for p in resources.files("smric_configs").iterdir() if p.name.endswith(".toml"))


def load_config(source: str | Path) -> tuple[dict[str, Any], Origin]:
    """Read a config from a path, or a shipped config by name (with or without ``.toml``).

    Returns
    -------
    config, origin
        The parsed TOML and where it came from (for messages and the run metadata).

    Raises
    ------
    ConfigError
        No such file nor shipped config, not UTF-8, or malformed TOML.
    """
    path = Path(source)
    if path.is_file():
        data, origin = path.read_bytes(), str(path)
    else:
        name = str(source)[:-5] if str(source).endswith(".toml") else str(source)
        res = resources.files("smric_configs") / f"{name}.toml"
        if not name or "/" in name or "\\" in name or not res.is_file():  # a path that is not a file is not a name
            raise ConfigError(f"no such file, and no shipped config of that name; shipped: "
                              f"{', '.join(shipped_configs())}", str(source) or "''")
        data, origin = res.read_bytes(), f"configs/{name}.toml"
    try:
        return tomllib.loads(data.decode("utf-8")), Origin(origin)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"malformed TOML: {exc}", origin) from None


def apply_overrides(cfg: dict[str, Any], assignments: list[str], where: str = "--set",
                    origin: Origin | None = None) -> dict[str, Any]:
    """Return a copy of ``cfg`` with ``a.b.c=value`` assignments applied (values as TOML literals).

    Parameters
    ----------
    where
        What gave them: ``--set`` (each key is then named ``--set KEY``), or a flag (``--duration``),
        named as it is.
    origin
        Records, per key, ``where`` it was set (see :meth:`Origin.place`).  A flag that sets a key a
        ``--set`` already set is refused: one of the two would be ignored.
    """
    out = copy.deepcopy(cfg)
    for item in assignments:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"expected KEY=VALUE, got {item!r}", where)
        key = ".".join(p.strip() for p in key.split("."))
        label = f"{where} {key}" if where == "--set" else where
        if origin is not None:
            earlier = origin.sources.get(key, "")
            if earlier.startswith("--set") and where != "--set":
                raise ConfigError(f"{earlier} and {where} both set {key}; give one of them", where)
            origin.sources[key] = label
        text = raw.strip()
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError as exc:
            if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.+-]*", text):  # not a bare word: broken TOML
                raise ConfigError(f"malformed TOML value {text!r} ({exc}); strings need quotes inside tables "
                                  "and lists, e.g. {type = 'step', time = 1.0, value = 2.0}", label) from None
            value = text  # a bare word: take it as a string (--set controller.name=ismc)
        node = out
        parts = [p.strip() for p in key.split(".")]
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"{part!r} is not a table", label)
        node[parts[-1]] = value
    return out


def validate(cfg: dict[str, Any], origin: str) -> None:
    """Reject unknown sections and keys (a typo must not silently fall back to a default)."""
    for section, value in cfg.items():
        if section not in _SECTIONS:
            raise ConfigError(f"unknown section {section!r}; known: {', '.join(_SECTIONS)}", origin)
        allowed = _SECTIONS[section]
        if allowed is not None:
            if not isinstance(value, dict):
                raise ConfigError("must be a table", f"{origin}:{section}")
            extra = sorted(set(value) - allowed)
            if extra:
                raise ConfigError(f"unknown key(s) {', '.join(extra)}; known: {', '.join(sorted(allowed))}",
                                  f"{origin}:{section}")
    controllers = cfg.get("controllers", {})
    if not isinstance(controllers, dict):
        raise ConfigError("must be a table of controller tables", f"{origin}:controllers")
    for name, table in controllers.items():
        if not isinstance(table, dict) or set(table) - {"gains", "options"}:
            raise ConfigError("a controller table holds only 'gains' and 'options'", f"{origin}:controllers.{name}")
        if not registry.known("controllers", name):  # a typo must not be ignored silently
            known = ", ".join(sorted(registry.available("controllers")))
            raise ConfigError(f"unknown controller {name!r}; known: {known}", f"{origin}:controllers.{name}")


@dataclass(frozen=True)
class Run:
    """Everything :func:`smric_cli.sim.engine.simulate` needs, plus what the log records."""

    plant: Plant
    law: ControlLaw
    scenario: Scenario
    report: dict[str, float]
    config: dict[str, Any]
    sensor: SensorModel


def load_plant(name: str) -> Plant:
    plant = registry.load("plants", name)
    if not isinstance(plant, Plant):
        raise ConfigError(f"registered plant {name!r} is not a smric_plants.base.Plant", "plant.name")
    return plant


def load_controller(name: str, plant: str | None = None) -> ControllerSpec:
    spec = registry.load("controllers", name, plant)
    if not isinstance(spec, ControllerSpec):
        raise ConfigError(f"registered controller {name!r} is not a ControllerSpec", "controller.name")
    return spec


def build_run(cfg: dict[str, Any], origin: str, controller: str | None = None) -> Run:
    """Resolve a validated config into a :class:`Run` for one controller.

    ``origin`` is the config's label (an :class:`Origin` when flags changed it); every message names
    a place as ``f"{origin}:{key}"``, which :func:`relabel` turns into the flag where one gave the value.
    """
    validate(cfg, origin)
    pcfg = cfg.get("plant", {})
    if "name" not in pcfg:
        raise ConfigError("missing plant.name", origin)
    try:
        plant = load_plant(pcfg["name"])
    except UnknownNameError as exc:
        raise ConfigError(str(exc), f"{origin}:plant.name") from None
    name = controller or cfg.get("controller", {}).get("name")
    where_name = "--controller" if controller else f"{origin}:controller.name"
    if not name:
        raise ConfigError("missing controller.name (or give --controller)", origin)
    try:
        spec = load_controller(name, plant.name)
    except UnknownNameError as exc:
        raise ConfigError(str(exc), where_name) from None
    if plant.name not in spec.plants:
        raise ConfigError(f"controller {name!r} is written for {', '.join(spec.plants)}, not {plant.name!r}",
                          where_name)
    ccfg = cfg.get("controllers", {}).get(name, {})
    law = spec.build(ccfg.get("gains"), ccfg.get("options"), where=f"{origin}:controllers.{name}")
    given = pcfg.get("params") or {}
    if not isinstance(given, dict):
        raise ConfigError("must be a table of parameter = value", f"{origin}:plant.params")
    for pname, value in given.items():
        number(value, f"{origin}:plant.params.{pname}")
    try:
        params = plant.param_vector(given)
    except KeyError as exc:
        raise ConfigError(f"unknown parameter {exc.args[0]!r}; known: {', '.join(plant.params)}",
                          f"{origin}:plant.params") from None
    x0 = pcfg.get("x0", list(plant.x0))
    if not isinstance(x0, list) or len(x0) != plant.n_states:
        raise ConfigError(f"needs a list of {plant.n_states} numbers {plant.states}", f"{origin}:plant.x0")
    x0a = np.array([number(v, f"{origin}:plant.x0[{i}]") for i, v in enumerate(x0)])
    sim = cfg.get("sim", {})
    period = number(cfg.get("controller", {}).get("period", 1e-3), f"{origin}:controller.period", positive=True)
    duration = number(sim.get("duration", 20.0), f"{origin}:sim.duration", positive=True)
    substeps = int(number(sim.get("substeps", 10), f"{origin}:sim.substeps", positive=True, integer=True))
    dist_cfg = cfg.get("disturbance", {})
    ref_cfg = cfg.get("reference", {})
    for table, names, section in ((dist_cfg, plant.disturbances, "disturbance"), (ref_cfg, plant.outputs, "reference")):
        extra = sorted(set(table) - set(names))
        if extra:
            raise ConfigError(f"unknown channel(s) {', '.join(extra)}; channels: {', '.join(names)}",
                              f"{origin}:{section}")
    dist = [parse_signal(dist_cfg.get(n, 0.0), f"{origin}:disturbance.{n}", n) for n in plant.disturbances]
    refs = [parse_signal(ref_cfg.get(n, 0.0), f"{origin}:reference.{n}", n) for n in plant.outputs]
    if plant.output_limits:  # every reference inside the plant's safe range, checked before anything runs
        ticks = np.arange(int(round(duration / period)) + 1) * period
        for output, sig, (lo, hi) in zip(plant.outputs, refs, plant.output_limits):  # not `name`: the law's
            values = sig(ticks)
            bad = np.flatnonzero((values < lo) | (values > hi) | ~np.isfinite(values))
            if bad.size:
                k = int(bad[0])
                raise ConfigError(f"the reference is {values[k]:.6g} at t = {ticks[k]:.6g} s, outside the safe range "
                                  f"[{lo:.6g}, {hi:.6g}] of {plant.name}'s {output} (its stops with a margin)",
                                  f"{origin}:reference.{output}")
    report = {k: number(v, f"{origin}:report.{k}") for k, v in cfg.get("report", {}).items()}
    scenario = Scenario(duration=duration, period=period, substeps=substeps, disturbances=dist,
                        references=refs, x0=x0a, params=params)
    if law.preview is not None:  # the rows evaluated ahead are sized by it: refused here, naming it, if absurd
        from smric_cli.signals import preview_ticks

        check_table_size(8.0 * 3 * len(refs) * preview_ticks(law.preview, period),
                         f"a reference preview of {law.preview:g} s", f"{origin}:controllers.{name}.gains.preview",
                         "a preview of a few seconds is plenty for any reference")
    seed = whole(cfg.get("seed", 0), f"{origin}:seed")
    sensor_cfg = cfg.get("sensor")
    if isinstance(sensor_cfg, dict) and "seed" not in sensor_cfg:
        sensor_cfg = {**sensor_cfg, "seed": seed}  # the top-level seed seeds what has none of its own
    elif sensor_cfg is None:
        sensor_cfg = {**plant.sensor, "seed": seed}
    sensor = build_sensor(plant, sensor_cfg, where=f"{origin}:sensor")
    resolved = copy.deepcopy(cfg)
    resolved.setdefault("controller", {})["name"] = name
    resolved["controllers"] = {name: {"gains": dict(law.gains), "options": dict(law.options)}}
    resolved["origin"] = str(origin)
    resolved["sensor"] = sensor.describe()
    return Run(plant=plant, law=law, scenario=scenario, report=report, config=resolved, sensor=sensor)


__all__ = ["Origin", "Run", "apply_overrides", "build_run", "load_config", "relabel", "shipped_configs", "validate",
           "UnknownNameError"]
