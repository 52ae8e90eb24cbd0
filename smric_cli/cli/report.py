"""``smric report RUN...``: metrics, plots and an HTML/Markdown report for one or more run logs."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import click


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
    Metric definitions: see the smric_cli.reports.metrics module docstring.
    """
    from smric_cli.reports.document import build_report, text_table  # numerics only when it runs

    # RUNS are not click.Path(exists=True): a bad file must be a LogFileError (one line, exit 2).
    rep = build_report(runs, out_dir, formats=("html", "md") if fmt == "both" else (fmt,),
                       plots=not no_plots, onset=onset, residual_from=residual_from)
    if as_json:
        payload = {"runs": [{"path": str(r.path), "label": r.label, "metrics": m}
                            for r, m in zip(rep.runs, rep.metrics)],
                   "written": [str(p) for p in rep.written]}
        click.echo(json.dumps(_json_safe(payload), indent=2))
        return
    click.echo(text_table([r.label for r in rep.runs], rep.metrics))
    click.echo("")
    for p in rep.written:
        click.echo(f"wrote {p}")
