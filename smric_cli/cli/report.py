"""``smric report RUN...``: metrics, plots and an HTML/Markdown report for one or more run logs."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import click

from smric_cli.reports import label_runs, load_run
from smric_cli.reports.document import text_table, write_reports
from smric_cli.reports.metrics import run_metrics


def _json_safe(v: Any) -> Any:
    """NaN/inf -> null, so the output is strict JSON."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_safe(x) for x in v]
    return v


@click.command("report")
@click.argument("runs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Output folder [default: 'report' next to the first run].")
@click.option("--json", "as_json", is_flag=True,
              help="Print the metrics as JSON on stdout (and nothing else there).")
@click.option("--format", "fmt", type=click.Choice(["html", "md", "both"]), default="both",
              show_default=True, help="Report document(s) to write.")
@click.option("--no-plots", is_flag=True, help="Skip the PNG plots.")
@click.option("--onset", type=float, default=None,
              help="Disturbance onset [s] [default: from the log, else 0].")
@click.option("--residual-from", type=float, default=None,
              help="Start of the residual-error window [s] [default: from the log, else 8].")
def report(runs: tuple[Path, ...], out_dir: Path | None, as_json: bool, fmt: str, no_plots: bool,
           onset: float | None, residual_from: float | None) -> None:
    """Report on one or more Parquet run logs: metrics table, PNG plots, HTML/Markdown.

    Several RUNS are compared side by side, one column (and one plot line) per run.
    """
    loaded = [load_run(p) for p in runs]  # raises LogFileError naming the bad file
    label_runs(loaded)
    metrics = [run_metrics(r.table, r.meta, onset=onset, residual_from=residual_from) for r in loaded]
    out_dir = out_dir if out_dir is not None else loaded[0].path.parent / "report"
    images: list[Path] = []
    if not no_plots:
        from smric_cli.reports.plots import plot_runs  # matplotlib only when plotting

        images = plot_runs(loaded, out_dir)
    docs = write_reports(loaded, metrics, images, out_dir, ("html", "md") if fmt == "both" else (fmt,))
    if as_json:
        payload = {"runs": [{"path": str(r.path), "label": r.label, "metrics": m}
                            for r, m in zip(loaded, metrics)],
                   "written": [str(p) for p in images + docs]}
        click.echo(json.dumps(_json_safe(payload), indent=2))
        return
    click.echo(text_table([r.label for r in loaded], metrics))
    click.echo("")
    for p in images + docs:
        click.echo(f"wrote {p}")
