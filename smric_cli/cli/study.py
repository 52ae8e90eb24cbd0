"""``smric study``: the design studies behind the docs, run through the product's engines.

Each sub-command prints its Markdown table and, with ``--out``, writes it (and its figure) to a
folder; ``--seeds A:B`` takes plants A..B-1 (``--seeds N``: 0..N-1), so CI runs a small version of
the same study.  ``--workers N`` / ``--scheduler ADDRESS`` spread the runs (:mod:`smric_cli.executor`).  See ``docs/ce150-design.md`` for the commands that make every table there.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import click

from smric_cli.cli.options import executor_options, out_dir
from smric_cli.errors import ConfigError


@click.group()
def study() -> None:
    """Design studies (tables and figures of the docs) through the batch engine."""


@study.group()
def ce150() -> None:
    """The CE 150 helicopter study: bar, limit, wind, printed, compare, claims, q (tuning: ``smric tune``)."""


_OUT = click.option("--out", type=click.Path(file_okay=False), default=None, callback=out_dir,
                    help="Folder for the Markdown table, JSON numbers and figures (default: print only).")
_SET = click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="Override a config key (TOML value).")


def _table_file(ctx: click.Context, param: click.Parameter, value: Path | None) -> Path | None:
    """The ``--per-plant`` file, refused before any work unless it ends in .csv or .parquet."""
    if value is not None and value.suffix not in (".csv", ".parquet"):
        raise ConfigError(f"must end in .csv or .parquet, got {value.name!r}", "--per-plant")
    return value


def _per_plant(what: str) -> Any:
    """The ``--per-plant FILE`` option: one row per plant (``what``), CSV or Parquet by the suffix, checked first."""
    return click.option("--per-plant", "per_plant", type=click.Path(dir_okay=False, path_type=Path), default=None,
                        callback=_table_file,
                        help=f"Write one row per plant ({what}) to this CSV or Parquet file (by suffix).")


def _seeds(text: str) -> tuple[int, ...]:
    from smric_cli.studies.ce150 import parse_seeds

    return parse_seeds(text, "--seeds")


def _bar_runs(tasks: list[tuple[dict[str, Any], tuple[int, ...]]], workers: int | None, scheduler: str | None,
              label: str) -> list[Any]:
    """The bar of each ``(config, seeds)`` task, with a compile notice and a progress bar over the plants.

    In this process the bar moves block by block; on workers (``--workers``, ``--scheduler``) it moves as
    each task comes back.
    """
    from smric_cli.cli.options import compile_notice
    from smric_cli.config import build_run
    from smric_cli.executor import SerialExecutor, make_executor
    from smric_cli.studies import ce150 as st

    if workers is None and scheduler is None:
        for cfg in {json.dumps(c, sort_keys=True, default=str): c for c, _ in tasks}.values():
            compile_notice(build_run(dict(cfg), "study"), entry="batch")
    with make_executor(workers, scheduler) as ex, \
            click.progressbar(length=sum(len(s) for _, s in tasks), label=label, file=sys.stderr,
                              show_eta=True) as pbar:
        if isinstance(ex, SerialExecutor):
            return [st.bar(c, s, progress=pbar.update) for c, s in tasks]
        done: dict[int, Any] = {}
        for i, res in ex.imap(st.bar_task, tasks):
            done[i] = res
            pbar.update(len(tasks[i][1]))
        return [done[i] for i in range(len(tasks))]


def _emit(out: Path | None, name: str, text: str, numbers: Any = None) -> None:
    click.echo(text)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / f"{name}.md").write_text(text, encoding="utf-8")
        if numbers is not None:
            (out / f"{name}.json").write_text(json.dumps(numbers, indent=1), encoding="utf-8")
        click.echo(f"wrote {out / (name + '.md')}", err=True)


_SEEDS = click.option("--seeds", default="100", show_default=True, metavar="N|A:B",
                      help="Plants: seeds A..B-1 (N: 0..N-1); ranges may be joined with commas.")


@ce150.command("bar")
@click.option("--config", "configs", multiple=True, default=("ce150",), show_default=True,
              help="Config(s) to put through the bar (path or shipped name); repeatable.")
@_SEEDS
@_per_plant("seed, parameters, each criterion's value, margin, verdict; one file per config, suffixed -2, -3, ... "
            "after the first")
@executor_options
@_SET
@_OUT
def bar_cmd(configs: tuple[str, ...], seeds: str, per_plant: Path | None, workers: int | None,
            scheduler: str | None, sets: tuple[str, ...], out: Path | None) -> None:
    """Pass count (95 % interval) and per-criterion failures of each config on plants ``--seeds``."""
    from smric_cli.studies import ce150 as st
    from smric_cli.studies import ce150_render as rd
    from smric_cli.studies.criterion import summary, write_rows

    plants = _seeds(seeds)
    cfgs = [st.study_config(c, sets)[0] for c in configs]
    results = _bar_runs([(c, plants) for c in cfgs], workers, scheduler, f"bar, {len(plants)} plants")
    _emit(out, "bar", rd.bar_markdown(results, list(configs)),
          [summary(r, c) for r, c in zip(results, configs)])
    if per_plant is not None:
        for i, r in enumerate(results):
            path = per_plant if i == 0 else per_plant.with_name(f"{per_plant.stem}-{i + 1}{per_plant.suffix}")
            write_rows(r.rows(), path)
            click.echo(f"wrote {path} ({configs[i]}: {len(r.seeds)} plants)", err=True)


@ce150.command("limit")
@click.option("--config", default="ce150", show_default=True, help="Config (path or shipped name): its reference, "
              "ballast, plants and bar.")
@_SEEDS
@click.option("--preview", type=float, default=0.0, show_default=True, metavar="P",
              help="Seconds the command may start before each transition (0: not before it starts).")
@click.option("--step", type=float, default=0.002, show_default=True, metavar="H",
              help="Command step [s]: one value of u2 per step.")
@click.option("--window", type=float, default=4.0, show_default=True, metavar="T",
              help="Seconds after each transition's start over which its error is counted.")
@_per_plant("seed, parameters, E per transition, the bound, whether it fails")
@executor_options
@_SET
@_OUT
def limit_cmd(config: str, seeds: str, preview: float, step: float, window: float, per_plant: Path | None,
              workers: int | None, scheduler: str | None, sets: tuple[str, ...], out: Path | None) -> None:
    """The least azimuth RMS error any law could reach on each plant (|u2| <= 1, the plant known exactly).

    Per plant, each judged transition of the azimuth reference is optimised over all tail commands
    from rest (L-BFGS-B, exact gradient, two starts: an upper estimate of the least); the table counts
    the plants whose bound reaches the bar's azimuth limit, which no law passes.  See
    smric_cli/studies/ce150_limit.py for the model and what it leaves out.

    Example: smric study ce150 limit --config ce150 --seeds 20000:20128 --workers 2 --preview 0.15
    """
    from smric_cli.executor import make_executor
    from smric_cli.studies import ce150 as st
    from smric_cli.studies import ce150_limit as lm
    from smric_cli.studies.criterion import write_rows

    plants = _seeds(seeds)
    cfg = st.study_config(config, sets)[0]
    lm.transitions(cfg, preview, window, step)  # bad input refused before any worker starts
    with make_executor(workers, scheduler) as ex, \
            click.progressbar(length=len(plants), label=f"limit, {len(plants)} plants", file=sys.stderr,
                              show_eta=True) as pbar:
        res = lm.limit(cfg, plants, preview=preview, step=step, window=window, executor=ex, progress=pbar.update)
    _emit(out, "limit", lm.limit_markdown(res), {**res.summary(), "rows": res.rows()})
    if per_plant is not None:
        write_rows(res.rows(), per_plant)
        click.echo(f"wrote {per_plant} ({len(res.seeds)} plants)", err=True)


@ce150.command("wind")
@click.option("--config", default="ce150", show_default=True, help="Config (path or shipped name).")
@_SEEDS
@click.option("--amplitudes", default="0,1,2,3,4,6,8,11", show_default=True, metavar="A,B,...",
              help="Wind amplitudes A in mNm (the elevation torque A sin t).")
@executor_options
@_SET
@_OUT
def wind_cmd(config: str, seeds: str, amplitudes: str, workers: int | None, scheduler: str | None,
             sets: tuple[str, ...], out: Path | None) -> None:
    """Pass rate against the wind amplitude, and the largest A still passing 85 %."""
    from smric_cli.studies import ce150 as st
    from smric_cli.studies import ce150_render as rd

    try:
        amps = [float(a) * 1e-3 for a in amplitudes.split(",") if a.strip()]
    except ValueError:
        raise ConfigError(f"expected comma-separated numbers in mNm, got {amplitudes!r}", "--amplitudes") from None
    if not amps or any(a < 0 for a in amps):
        raise ConfigError(f"expected non-negative amplitudes in mNm, got {amplitudes!r}", "--amplitudes")
    plants = _seeds(seeds)
    cfg = st.study_config(config, sets)[0]
    results = _bar_runs([(st.with_wind(cfg, a), plants) for a in amps], workers, scheduler,
                        f"wind, {len(amps)} amplitudes x {len(plants)} plants")
    w = st.WindResult(amplitudes=tuple(amps), results=results)
    nums = {"amplitudes_nm": list(w.amplitudes), "pass": [r.n_pass for r in w.results], "plants": len(plants),
            "largest_passing_nm": w.largest_passing}
    _emit(out, "wind", rd.wind_markdown(w), nums)


@ce150.command("printed")
@click.option("--config", default="ce150-printed", show_default=True, help="The printed design's config.")
@_SET
@_OUT
def printed_cmd(config: str, sets: tuple[str, ...], out: Path | None) -> None:
    """The printed design with and without the motor lags (T1 = T2 = 2 ms): first stop, and the figure."""
    from smric_cli.studies import ce150 as st
    from smric_cli.studies import ce150_render as rd
    from smric_cli.studies import ce150_steps as sx

    cases = sx.printed(st.study_config(config, sets)[0])
    nums = [{"case": c.label, "first_stop_s": c.first_stop, "rms_deg": list(c.rms_deg), "sat": c.sat} for c in cases]
    _emit(out, "printed", rd.printed_markdown(cases), nums)
    if out is not None:
        lag = next(c for c in cases if c.lags and c.wind_nm == 0)
        free = next(c for c in cases if not c.lags and c.wind_nm == 0 and c.eta2 == lag.eta2)
        rd.plot_printed(lag.resp, free.resp, str(out / "ce150-printed.png"))
        click.echo(f"wrote {out / 'ce150-printed.png'}", err=True)


@ce150.command("compare")
@click.option("--smric", "c_smric", default="ce150-tuned-smric", show_default=True, help="I-SMRIC config.")
@click.option("--ric-ismc", "c_ric", default="ce150-ric-ismc", show_default=True, help="RIC-ISMC config.")
@click.option("--ndob-ismc", "c_ndob", default="ce150-ndob-ismc", show_default=True, help="NDOB-ISMC config.")
@_SEEDS
@_OUT
def compare_cmd(c_smric: str, c_ric: str, c_ndob: str, seeds: str, out: Path | None) -> None:
    """Step metrics and pass rates of the three laws (and I-SMRIC at 0.7 beta) under uncertainty and the bar."""
    import numpy as np  # lazy: `smric study ce150 --help` imports no numpy

    from smric_cli.studies import ce150_render as rd
    from smric_cli.studies import ce150_steps as sx

    groups = sx.compare(sx.comparison_configs(c_smric, c_ric, c_ndob), _seeds(seeds))
    text = "".join(f"\n### {cond}\n\n" + rd.compare_markdown(tables) for cond, tables in groups.items())
    vs = sx.verdicts(groups)
    text += "\n### The paper's claims, claim by claim (medians over the plants)\n\n" + rd.verdict_markdown(vs)
    nums = {cond: {t.label: {"pass": t.n_pass, **{f"{m}_{'theta' if a == 0 else 'psi'}":
                                                   float(np.nanmedian(t.values[a][m])) for a in (0, 1)
                                                   for m in sx.METRICS}} for t in ts} for cond, ts in groups.items()}
    nums["verdicts"] = [{"condition": v.condition, "metric": v.metric, "axis": "theta" if v.axis == 0 else "psi",
                         "ours": v.ours, "theirs": v.theirs, "ours_median": v.ours_median,
                         "theirs_median": v.theirs_median, "holds": v.holds} for v in vs]
    _emit(out, "compare", text, nums)
    if out is not None:
        rd.plot_compare(groups, str(out / "ce150-compare.png"))
        click.echo(f"wrote {out / 'ce150-compare.png'}", err=True)


@ce150.command("claims")
@click.option("--smric", "c_smric", multiple=True, required=True, help="I-SMRIC design of one tuning seed; repeat per seed.")
@click.option("--ric-ismc", "c_ric", multiple=True, required=True, help="RIC-ISMC design, same order of seeds.")
@click.option("--ndob-ismc", "c_ndob", multiple=True, required=True, help="NDOB-ISMC design, same order of seeds.")
@click.option("--conditions", default="nominal,uncertainty,bar", show_default=True,
              help="Conditions: nominal (the nominal plant), uncertainty (plants, no wind or ballast), bar.")
@_SEEDS
@executor_options
@_OUT
def claims_cmd(c_smric: tuple[str, ...], c_ric: tuple[str, ...], c_ndob: tuple[str, ...], conditions: str, seeds: str,
               workers: int | None, scheduler: str | None, out: Path | None) -> None:
    """Fig. 5/6 decided: each claim per tuning seed (median difference, bootstrap interval over the plants)."""
    from smric_cli.studies import ce150_render as rd
    from smric_cli.studies import ce150_steps as sx

    if not len(c_smric) == len(c_ric) == len(c_ndob):
        raise ConfigError(f"give one design per tuning seed for each law ({len(c_smric)}, {len(c_ric)}, "
                          f"{len(c_ndob)} given)", "--smric")
    conds = tuple(c.strip() for c in conditions.split(",") if c.strip())
    bad = [c for c in conds if c not in sx.CONDITIONS]
    if bad or not conds:
        raise ConfigError(f"unknown condition(s) {', '.join(bad) or '(none)'}; known: {', '.join(sx.CONDITIONS)}",
                          "--conditions")
    plants = _seeds(seeds)
    from smric_cli.executor import make_executor

    designs = [sx.comparison_configs(a, b, c) for a, b, c in zip(c_smric, c_ric, c_ndob)]
    with make_executor(workers, scheduler) as ex:
        by_seed = sx.compare_many(designs, plants, conds, with_pass=False, executor=ex)
    cs = sx.claims(by_seed)
    nums = [{"condition": c.condition, "metric": c.metric, "axis": "theta" if c.axis == 0 else "psi", "ours": c.ours,
             "theirs": c.theirs, "per_seed": [list(p) for p in c.per_seed], "verdict": c.verdict} for c in cs]
    _emit(out, "claims", rd.claims_markdown(cs), nums)
    if out is not None:
        rd.plot_claims(cs, str(out / "ce150-compare.png"))
        click.echo(f"wrote {out / 'ce150-compare.png'}", err=True)


@ce150.command("q")
@click.option("--config", default="ce150-printed", show_default=True, help="The printed design (lead RIC).")
@_OUT
def q_cmd(config: str, out: Path | None) -> None:
    """Closed-loop Q-filter equivalence: tau_dis_hat/d against Q(jw), and the lead's phase, over a sweep."""
    import numpy as np  # lazy: `smric study ce150 --help` imports no numpy

    from smric_cli.studies import ce150 as st
    from smric_cli.studies import ce150_render as rd
    from smric_cli.studies import ce150_steps as sx

    pts = sx.q_sweep(st.study_config(config)[0])
    nums = [{"axis": p.axis, "w": p.w, "T": p.T, "gain": abs(p.measured), "phase_deg": float(np.degrees(np.angle(p.measured))),
             "gain_Q": abs(p.theory), "phase_Q_deg": float(np.degrees(np.angle(p.theory))),
             "lead_phase_deg": float(np.degrees(np.angle(p.lead)))} for p in pts]
    _emit(out, "q", rd.q_markdown(pts), nums)
