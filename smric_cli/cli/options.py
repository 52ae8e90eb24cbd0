"""Option decorators shared by commands, and the config resolution they feed."""

from __future__ import annotations

from typing import Any, Callable

import click

from smric_cli.errors import ConfigError

F = Callable[..., Any]


def config_options(fn: F) -> F:
    """``--config``, ``--set`` and ``--gain``: where a run's settings come from."""
    fn = click.option("--gain", "gains", multiple=True, metavar="[CONTROLLER:]NAME=VALUE",
                      help="Override a gain of the selected controller(s) that have it, or of the "
                           "named one; repeatable.")(fn)
    fn = click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
                      help="Override any config key (dotted path, TOML value), e.g. sim.duration=5.")(fn)
    fn = click.option("--config", "config", metavar="NAME|PATH", default=None,
                      help="Run config: a TOML file or a shipped config name (default: the plant's).")(fn)
    return fn


def resolve_config(config: str | None, plant: str | None, sets: tuple[str, ...]) -> tuple[dict[str, Any], str]:
    """Load ``config`` (or the plant's shipped config) and apply ``--set`` overrides."""
    from smric_cli.config import apply_overrides, load_config, load_plant, shipped_configs  # lazy: fast --help

    if config is None and plant is not None and plant not in shipped_configs():
        load_plant(plant)  # an unknown plant is reported as such, not as a missing config
        cfg, origin = {"plant": {"name": plant}}, f"--plant {plant}"
    else:
        cfg, origin = load_config(config or plant or "example")
    if plant:
        cfg.setdefault("plant", {})["name"] = plant
    return apply_overrides(cfg, list(sets)), origin


def gain_overrides(cfg: dict[str, Any], selected: list[str], gains: tuple[str, ...]) -> dict[str, Any]:
    """Apply ``--gain [CONTROLLER:]NAME=VALUE`` to ``controllers.<controller>.gains``.

    Without a prefix the gain goes to every selected controller that has a gain of that name
    (so ``--compare ismc,ndobc --gain c1=3`` changes ismc only); a name no selected controller
    knows is an error.
    """
    from smric_cli.config import apply_overrides, load_controller

    plant = (cfg.get("plant") or {}).get("name")
    known = {name: load_controller(name, plant).gains for name in selected}
    assignments = []
    for item in gains:
        target, sep, rest = item.partition(":")
        names = [target] if sep else selected
        body = rest if sep else item
        if sep and target not in known:
            raise ConfigError(f"{target!r} is not a selected controller ({', '.join(selected)})", f"--gain {item}")
        key = body.partition("=")[0].strip()
        hits = [n for n in names if key in known[n]]
        if not hits:
            raise ConfigError(f"unknown gain {key!r}; gains: " +
                              "; ".join(f"{n}: {', '.join(known[n])}" for n in names), f"--gain {item}")
        assignments += [f"controllers.{n}.gains.{body}" for n in hits]
    return apply_overrides(cfg, assignments, where="--gain")


def config_from_log(path: str) -> tuple[dict[str, Any], str]:
    """The resolved config stored in a smric log (run log or Monte Carlo summary), for ``--from``.

    Raises
    ------
    LogFileError
        Not a readable Parquet file, not a smric log, a format this smric cannot read, or no config.
    """
    import pyarrow.parquet as pq

    from smric_cli.errors import LogFileError
    from smric_cli.logs.schema import FORMAT_KEY, META_KEY, READABLE_FORMATS, loads

    try:
        meta_raw = pq.read_schema(path).metadata or {}
    except (OSError, ValueError) as exc:
        raise LogFileError(f"{path}: not a readable Parquet log ({exc})") from None
    if META_KEY not in meta_raw:
        raise LogFileError(f"{path}: not a smric log (no smric metadata)")
    meta = loads(meta_raw[META_KEY])
    fmt = int(meta_raw.get(FORMAT_KEY, str(meta.get("format", 1)).encode()))
    if fmt not in READABLE_FORMATS:
        raise LogFileError(f"{path}: log format {fmt}; this smric reads formats {', '.join(map(str, READABLE_FORMATS))}")
    cfg = dict(meta.get("config") or {})
    if not cfg:
        raise LogFileError(f"{path}: the log holds no config to re-run")
    origin = str(cfg.pop("origin", path))
    return cfg, origin  # the scenario's own origin, so that the new log stores the very same config


def compile_notice(run: Any) -> None:
    """Say so when the loops of a run's plant, law and sensor are compiled for the first time (seconds, once)."""
    from smric_cli.sim import codegen

    if codegen.compiles(run.plant, run.law) and not codegen.is_cached(run.plant, run.law, run.sensor):
        click.echo(f"compiling the loops of {run.plant.name} under {run.law.name} (first run only, then cached; "
                   "about 10-30 s) ...", err=True)
