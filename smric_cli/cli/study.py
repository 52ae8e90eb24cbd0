"""``smric study``: the design studies behind the docs, run through the product's engines.

Each sub-command prints its Markdown table and, with ``--out``, writes it (and its figure) to a
folder; ``--seeds N`` takes the first ``N`` test plants (seeds 0..N-1), so CI runs a small version
of the same study.  See ``docs/ce150-design.md`` for the commands that make every table there.
"""

from __future__ import annotations

import json

import numpy as np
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
@click.option("--training", is_flag=True, help="Training plants instead: seeds 1000..1000+N-1.")
@_SET
@_OUT
def bar_cmd(configs: tuple[str, ...], seeds: int, training: bool, sets: tuple[str, ...], out: Path | None) -> None:
    """Pass count and per-criterion failures of each config on the test (or training) plants."""
    from smric_cli.studies import ce150 as st

    results = [st.bar(st.study_config(c, sets)[0], _seeds(seeds, 1000 if training else 0)) for c in configs]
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


@ce150.command("tune")
@click.option("--controller", type=click.Choice(["smric", "ric-ismc", "ndob-ismc"]), required=True)
@click.option("--config", default="ce150", show_default=True, help="The scenario tuned for (the bar).")
@click.option("--budget", type=int, default=120, show_default=True, help="Evaluations (the start point's included).")
@click.option("--seeds", type=int, default=64, show_default=True, help="Training plants: seeds 1000..1000+N-1.")
@click.option("--rng-seed", type=int, default=0, show_default=True, help="Seed of the search itself.")
@click.option("--from-config", "from_config", is_flag=True,
              help="Start from the config's gains instead of the common start point.")
@click.option("--write", "write", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="Config file to write with the tuned gains.")
@_SET
def tune_cmd(controller: str, config: str, budget: int, seeds: int, rng_seed: int, from_config: bool,
             write: Path, sets: tuple[str, ...]) -> None:
    """Seeded (1+1) random search on the training plants; writes the tuned config."""
    from smric_cli.studies import ce150 as st

    cfg, _ = st.study_config(config, sets)
    cfg = st.with_gains(cfg, controller)
    start = st.config_to_point(cfg, controller) if from_config else None
    res = st.tune(cfg, controller, _seeds(seeds, 1000), budget, start=start, rng_seed=rng_seed,
                  log=lambda s: click.echo(s, err=True))
    tuned = st.point_to_config(cfg, controller, res.best)
    tuned["controllers"] = {controller: tuned["controllers"][controller]}
    tuned["description"] = f"CE 150: {controller} tuned by `smric study ce150 tune` ({budget} evaluations, " \
                           f"training seeds 1000..{999 + seeds}, search seed {rng_seed})"
    header = (f"Written by: smric study ce150 tune --controller {controller} --config {config} --budget {budget} "
              f"--seeds {seeds} --rng-seed {rng_seed}{' --from-config' if from_config else ''}\n"
              f"Training score {res.best_score:.3f}: {res.best_pass} of {seeds} training plants pass the bar.")
    write.write_text(st.to_toml(tuned, header), encoding="utf-8")
    click.echo(f"{controller}: {res.best_pass}/{seeds} training plants pass; wrote {write}")


@ce150.command("compare")
@click.option("--smric", "c_smric", default="ce150-tuned-smric", show_default=True, help="I-SMRIC config.")
@click.option("--ric-ismc", "c_ric", default="ce150-ric-ismc", show_default=True, help="RIC-ISMC config.")
@click.option("--ndob-ismc", "c_ndob", default="ce150-ndob-ismc", show_default=True, help="NDOB-ISMC config.")
@click.option("--seeds", type=int, default=100, show_default=True, help="Test plants: seeds 0..N-1.")
@_OUT
def compare_cmd(c_smric: str, c_ric: str, c_ndob: str, seeds: int, out: Path | None) -> None:
    """Step metrics and pass rates of the three laws (and I-SMRIC at 0.7 beta) under uncertainty and the bar."""
    from smric_cli.studies import ce150 as st

    groups = st.compare(st.comparison_configs(c_smric, c_ric, c_ndob), _seeds(seeds))
    text = "".join(f"\n### {cond}\n\n" + st.compare_markdown(tables) for cond, tables in groups.items())
    vs = st.verdicts(groups)
    text += "\n### The paper's claims, claim by claim (medians over the plants)\n\n" + st.verdict_markdown(vs)
    nums = {cond: {t.label: {"pass": t.n_pass, **{f"{m}_{'theta' if a == 0 else 'psi'}":
                                                   float(np.nanmedian(t.values[a][m])) for a in (0, 1)
                                                   for m in st.METRICS}} for t in ts} for cond, ts in groups.items()}
    nums["verdicts"] = [{"condition": v.condition, "metric": v.metric, "axis": "theta" if v.axis == 0 else "psi",
                         "ours": v.ours, "theirs": v.theirs, "ours_median": v.ours_median,
                         "theirs_median": v.theirs_median, "holds": v.holds} for v in vs]
    _emit(out, "compare", text, nums)
    if out is not None:
        st.plot_compare(groups, str(out / "ce150-compare.png"))
        click.echo(f"wrote {out / 'ce150-compare.png'}", err=True)


@ce150.command("q")
@click.option("--config", default="ce150-printed", show_default=True, help="The printed design (lead RIC).")
@_OUT
def q_cmd(config: str, out: Path | None) -> None:
    """Closed-loop Q-filter equivalence: tau_dis_hat/d against Q(jw), and the lead's phase, over a sweep."""
    from smric_cli.studies import ce150 as st

    pts = st.q_sweep(st.study_config(config)[0])
    nums = [{"axis": p.axis, "w": p.w, "T": p.T, "gain": abs(p.measured), "phase_deg": float(np.degrees(np.angle(p.measured))),
             "gain_Q": abs(p.theory), "phase_Q_deg": float(np.degrees(np.angle(p.theory))),
             "lead_phase_deg": float(np.degrees(np.angle(p.lead)))} for p in pts]
    _emit(out, "q", st.q_markdown(pts), nums)
