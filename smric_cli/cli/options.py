"""Option decorators shared by commands, and the config resolution they feed."""

from __future__ import annotations

from typing import Any, Callable

import click

from smric_cli.config import apply_overrides, load_config

F = Callable[..., Any]


def config_options(fn: F) -> F:
    """``--config``, ``--set`` and ``--gain``: where a run's settings come from."""
    fn = click.option("--gain", "gains", multiple=True, metavar="NAME=VALUE",
                      help="Override a gain of the selected controller(s); repeatable.")(fn)
    fn = click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
                      help="Override any config key (dotted path, TOML value), e.g. sim.duration=5.")(fn)
    fn = click.option("--config", "config", metavar="NAME|PATH", default=None,
                      help="Run config: a TOML file or a shipped config name (default: the plant's).")(fn)
    return fn


def resolve_config(config: str | None, plant: str | None, sets: tuple[str, ...]) -> tuple[dict[str, Any], str]:
    """Load ``config`` (or the plant's shipped config) and apply ``--set`` overrides."""
    cfg, origin = load_config(config or plant or "example")
    if plant:
        cfg.setdefault("plant", {})["name"] = plant
    return apply_overrides(cfg, list(sets)), origin


def gain_overrides(cfg: dict[str, Any], controller: str, gains: tuple[str, ...]) -> dict[str, Any]:
    """Apply ``--gain NAME=VALUE`` to ``controllers.<controller>.gains``."""
    return apply_overrides(cfg, [f"controllers.{controller}.gains.{g}" for g in gains], where="--gain")
