"""``smric study``: the design studies behind the docs, run through the product's engines.

Each sub-command prints its Markdown table and, with ``--out``, writes it (and its figure) to a
folder; ``--seeds N`` takes the first ``N`` test plants (seeds 0..N-1), so CI runs a small version
of the same study.  See ``docs/ce150-design.md`` for the commands that make every table there.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click

from smric_cli.errors import ConfigError


@click.group()
def study() -> None:
    """Design studies (tables and figures of the docs) through the batch engine."""


@study.group()
def ce150() -> None:
    """The CE 150 helicopter study (issue 8): bar, wind, printed, compare, tune, q."""


_OUT = click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
                    help="Folder for the Markdown table, JSON numbers and figures (default: print only).")
_SET = click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="Override a config key (TOML value).")


def _seeds(n: int, first: int = 0) -> tuple[int, ...]:
    if n < 1:
        raise ConfigError(f"must be >= 1, got {n}", "--seeds")
    return tuple(range(first, first + n))


def _emit(out: Path | None, name: str, text: str, numbers: Any = None) -> None:
    click.echo(text)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / f"{name}.md").write_text(text, encoding="utf-8")
        if numbers is not None:
            (out / f"{name}.json").write_text(json.dumps(numbers, indent=1), encoding="utf-8")
        click.echo(f"wrote {out / (name + '.md')}", err=True)


@ce150.command("bar")
@click.option("--config", "configs", multiple=True, default=("ce150",), show_default=True,
              help="Config(s) to put through the bar (path or shipped name); repeatable.")
@click.option("--seeds", type=int, default=100, show_default=True, help="Test plants: seeds 0..N-1.")
@_SET
@_OUT
def bar_cmd(configs: tuple[str, ...], seeds: int, sets: tuple[str, ...], out: Path | None) -> None:
    """Pass count and per-criterion failures of each config on the test plants."""
    from smric_cli.studies import ce150 as st

    results = [st.bar(st.study_config(c, sets)[0], _seeds(seeds)) for c in configs]
    _emit(out, "bar", st.bar_markdown(results, list(configs)), [r.summary() for r in results])


@ce150.command("wind")
@click.option("--config", default="ce150", show_default=True, help="Config (path or shipped name).")
@click.option("--seeds", type=int, default=100, show_default=True, help="Test plants: seeds 0..N-1.")
@click.option("--amplitudes", default="0,1,2,3,4,6,8,11", show_default=True, metavar="A,B,...",
              help="Wind amplitudes A in mNm (the elevation torque A sin t).")
@_SET
@_OUT
def wind_cmd(config: str, seeds: int, amplitudes: str, sets: tuple[str, ...], out: Path | None) -> None:
    """Pass rate against the wind amplitude, and the largest A still passing 85 %."""
    from smric_cli.studies import ce150 as st

    try:
        amps = [float(a) * 1e-3 for a in amplitudes.split(",") if a.strip()]
    except ValueError:
        raise ConfigError(f"expected comma-separated numbers in mNm, got {amplitudes!r}", "--amplitudes") from None
    if not amps or any(a < 0 for a in amps):
        raise ConfigError(f"expected non-negative amplitudes in mNm, got {amplitudes!r}", "--amplitudes")
    w = st.wind(st.study_config(config, sets)[0], _seeds(seeds), amps)
    nums = {"amplitudes_nm": list(w.amplitudes), "pass": [r.n_pass for r in w.results], "plants": seeds,
            "largest_passing_nm": w.largest_passing}
    _emit(out, "wind", st.wind_markdown(w), nums)


@ce150.command("printed")
@click.option("--config", default="ce150-printed", show_default=True, help="The printed design's config.")
@_SET
@_OUT
def printed_cmd(config: str, sets: tuple[str, ...], out: Path | None) -> None:
    """The printed design with and without the motor lags (T1 = T2 = 2 ms): first stop, and the figure."""
    from smric_cli.studies import ce150 as st

    cases = st.printed(st.study_config(config, sets)[0])
    nums = [{"case": c.label, "first_stop_s": c.first_stop, "rms_deg": list(c.rms_deg), "sat": c.sat} for c in cases]
    _emit(out, "printed", st.printed_markdown(cases), nums)
    if out is not None:
        lag = next(c for c in cases if c.lags and c.wind_nm == 0)
        free = next(c for c in cases if not c.lags and c.wind_nm == 0 and c.eta2 == lag.eta2)
        st.plot_printed(lag.resp, free.resp, str(out / "ce150-printed.png"))
        click.echo(f"wrote {out / 'ce150-printed.png'}", err=True)
