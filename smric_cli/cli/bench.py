"""``smric bench``: performance figures (``smric bench sim``)."""

from __future__ import annotations

import json
from pathlib import Path

import click


@click.group()
def bench() -> None:
    """Benchmarks of smric against compiled reference code."""


@bench.command("sim")
@click.option("--steps", type=click.IntRange(min=1), default=200_000, show_default=True,
              help="RK4 steps of the reference workload (dt 1e-4).")
@click.option("--repeats", type=click.IntRange(min=1), default=5, show_default=True,
              help="Timed repeats (the median is reported).")
@click.option("--reference", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="reference_loop.c [default: shared/bench/reference_loop.c above the cwd or package].")
@click.option("--batch", "batch_size", type=click.IntRange(min=0), default=10_000, show_default=True,
              help="Perturbed plants in the Monte Carlo batch (0: skip).")
@click.option("--batch-duration", type=click.FloatRange(min=0, min_open=True), default=20.0,
              show_default=True, help="Simulated seconds of the batch.")
@click.option("--single-thread/--no-single-thread", default=True, show_default=True,
              help="Also time the batch on one thread, to show scaling.")
@click.option("--whole-sim/--no-whole-sim", default=True, show_default=True,
              help="Time a whole `smric sim` run as a subprocess.")
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON.")
def sim(steps: int, repeats: int, reference: Path | None, batch_size: int, batch_duration: float,
        single_thread: bool, whole_sim: bool, as_json: bool) -> None:
    """Simulation speed: per-step time vs C, Monte Carlo throughput, whole `smric sim`."""
    from smric_cli.bench import simbench

    echo = None if as_json else (lambda msg: click.echo(msg, err=True))
    result = simbench.run(n_steps=steps, repeats=repeats, reference=reference, batch=batch_size,
                          batch_duration=batch_duration, single_thread=single_thread, whole_sim=whole_sim,
                          echo=echo)
    if as_json:
        click.echo(json.dumps(result, indent=2))
    else:
        for line in simbench.format_lines(result):
            click.echo(line)
