"""PNG plots of one or several runs, overlaid one line per run.

Figures are built with :class:`matplotlib.figure.Figure` on the Agg canvas, never through pyplot,
so nothing needs a display and no global figure state leaks between calls.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from smric_cli.reports import Run

__all__ = ["plot_runs", "PLOTS"]

DPI = 100


def _union(runs: Sequence[Run], key: Callable[[Run], list[str]]) -> list[str]:
    seen: dict[str, None] = {}
    for r in runs:
        seen.update(dict.fromkeys(key(r)))
    return list(seen)


def _has_data(runs: Sequence[Run], cols: list[str]) -> bool:
    return any(np.any(np.isfinite(r.column(c))) for r in runs for c in cols)


def _outputs(r: Run) -> list[str]:
    return list((r.meta.get("plant") or {}).get("outputs") or r.names("y_"))


def _inputs(r: Run) -> list[str]:
    return list((r.meta.get("plant") or {}).get("inputs") or [n for n in r.names("u_")
                                                               if not n.startswith("cmd_")])


def _grid(names: list[str], title: str) -> tuple[Figure, list]:
    fig = Figure(figsize=(9.5, 2.4 * len(names) + 0.6), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
    fig.suptitle(title)
    axes[-1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return fig, list(axes)


def _save(fig: Figure, axes: list, path: Path) -> Path:
    # One legend outside the axes: it never hides a trace, and loc="best" is slow on long runs.
    handles: dict[str, object] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    if handles:
        fig.legend(list(handles.values()), list(handles), loc="outside right upper", fontsize="small")
    fig.savefig(path, format="png", metadata={"Software": None})  # no version stamp: stable bytes
    return path


Series = list[tuple[str, np.ndarray, dict, bool]]


def _same(arrays: list[np.ndarray]) -> bool:
    return all(a.shape == arrays[0].shape and np.allclose(a, arrays[0], equal_nan=True) for a in arrays)


def _plot_lines(runs: Sequence[Run], out: Path, title: str, names: list[str],
                series: Callable[[Run, str], Series]) -> Path:
    """One subplot per name; ``series(run, name)`` gives (label, values, style, shared) tuples.

    A *shared* series (reference, true disturbance) that is identical in every run is drawn once,
    in black, instead of once per run.
    """
    fig, axes = _grid(names, title)
    times = [r.column("t") for r in runs]
    for ax, name in zip(axes, names):
        per_run = [series(r, name) for r in runs]
        for j, (label, _, style, shared) in enumerate(per_run[0] if per_run else []):
            vals = [s[j][1] for s in per_run]
            if shared and len(runs) > 1 and _same(vals) and _same(times):
                if np.any(np.isfinite(vals[0])):
                    ax.plot(times[0], vals[0], color="k", label=label.strip(), **style)
                continue
            for i, (r, t, v) in enumerate(zip(runs, times, vals)):
                if np.any(np.isfinite(v)):
                    ax.plot(t, v, color=f"C{i % 10}", label=f"{r.label} {label}".strip(), **style)
        ax.set_ylabel(name)
    return _save(fig, axes, out)


def plot_outputs(runs: Sequence[Run], out: Path) -> Path | None:
    names = _union(runs, _outputs)
    return _plot_lines(runs, out, "Outputs and references", names, lambda r, n: [
        ("", r.column(f"y_{n}"), {"lw": 1.2}, False),
        ("ref", r.column(f"ref_{n}"), {"lw": 1.0, "ls": "--", "alpha": 0.8}, True)]) if names else None


def plot_errors(runs: Sequence[Run], out: Path) -> Path | None:
    names = _union(runs, _outputs)
    return _plot_lines(runs, out, "Tracking errors e = y - ref", [f"e_{n}" for n in names], lambda r, n: [
        ("", r.column(f"y_{n[2:]}") - r.column(f"ref_{n[2:]}"), {"lw": 1.2}, False)]) if names else None


def _cmd(r: Run, name: str) -> np.ndarray:
    # The commanded control only adds information where saturation made it differ.
    cmd, u = r.column(f"u_cmd_{name}"), r.column(f"u_{name}")
    return np.full(len(u), np.nan) if np.allclose(cmd, u, equal_nan=True) else cmd


def plot_controls(runs: Sequence[Run], out: Path) -> Path | None:
    names = _union(runs, _inputs)
    title = "Controls: applied, and commanded (dotted) where saturated"
    return _plot_lines(runs, out, title, names, lambda r, n: [
        ("cmd", _cmd(r, n), {"lw": 0.8, "ls": ":"}, False),
        ("", r.column(f"u_{n}"), {"lw": 1.2}, False)]) if names else None


def plot_sigma(runs: Sequence[Run], out: Path) -> Path | None:
    names = _union(runs, lambda r: [c for c in r.table.column_names if c.startswith("sigma")])
    if not _has_data(runs, names):
        return None
    return _plot_lines(runs, out, "Sliding variables", names,
                       lambda r, n: [("", r.column(n), {"lw": 1.2}, False)])


def _estimate(r: Run, name: str) -> np.ndarray:
    # A controller without an estimator logs dhat as zeros or NaN: leave it out of the plot.
    v = r.column(name)
    return v if np.any(np.nan_to_num(v) != 0) else np.full(len(v), np.nan)


def _estimates_w(r: Run) -> bool:
    """Whether the run's ``dhat`` estimates the disturbance ``w`` itself (an NDOB does; a RIC's
    ``dhat`` is its compensation term, in input units, so it gets a figure of its own)."""
    return str((r.meta.get("controller") or {}).get("estimates", "")).startswith("w")


def _dhat_names(runs: Sequence[Run]) -> list[str]:
    return _union(runs, lambda r: [c for c in r.table.column_names if c.startswith("dhat")])


def plot_disturbance(runs: Sequence[Run], out: Path) -> Path | None:
    """True disturbance ``w_i`` (dashed) against the estimates ``dhat<i>`` of the runs that estimate
    ``w`` (``meta["controller"]["estimates"]`` starts with ``w``), paired by position."""
    ws = _union(runs, lambda r: r.names("w_"))
    dh = _dhat_names(runs)
    if not (_has_data(runs, [f"w_{w}" for w in ws]) or
            any(_estimates_w(r) and np.any(np.isfinite(_estimate(r, d))) for r in runs for d in dh)):
        return None
    rows = [" / ".join(p for p in (f"w_{ws[i]}" if i < len(ws) else "", dh[i] if i < len(dh) else "") if p)
            for i in range(max(len(ws), len(dh)))]

    def series(r: Run, row: str) -> Series:
        i = rows.index(row)
        s: Series = []
        if i < len(ws):
            s.append((f"w_{ws[i]}", r.column(f"w_{ws[i]}"), {"lw": 1.0, "ls": "--"}, True))
        if i < len(dh):  # every run gives the same series; NaN hides the ones that do not apply
            s.append((dh[i], _estimate(r, dh[i]) if _estimates_w(r) else _nan_like(r), {"lw": 1.2}, False))
        return s

    return _plot_lines(runs, out, "Disturbance w (dashed) and its estimates", rows, series)


def plot_compensation(runs: Sequence[Run], out: Path) -> Path | None:
    """The compensation ``dhat`` of runs whose estimate is not ``w`` itself (e.g. the RIC's
    ``-eta sigma``, which cancels the lumped matched disturbance in input units)."""
    dh = _dhat_names(runs)
    others = [r for r in runs if not _estimates_w(r)]
    if not any(np.any(np.isfinite(_estimate(r, d))) for r in others for d in dh):
        return None
    return _plot_lines(runs, out, "Disturbance compensation (input units)", dh,
                       lambda r, n: [("", _nan_like(r) if _estimates_w(r) else _estimate(r, n), {"lw": 1.2}, False)])


def _nan_like(r: Run) -> np.ndarray:
    return np.full(r.table.num_rows, np.nan)


def plot_lateness(runs: Sequence[Run], out: Path) -> Path | None:
    """Histogram of tick lateness in ms; only for runs that measured it (real-time loops)."""
    data = [(r.label, r.column("lateness")) for r in runs]
    data = [(lab, v[np.isfinite(v)] * 1e3) for lab, v in data if np.any(np.isfinite(v))]
    if not data:
        return None
    fig, axes = _grid(["ticks"], "Loop lateness")
    axes[0].set_xlabel("lateness [ms]")
    for lab, v in data:
        axes[0].hist(v, bins=50, alpha=0.5, label=lab)
    axes[0].set_yscale("log")
    return _save(fig, axes, out)


#: file stem -> plot function; order is the report's order.
PLOTS: dict[str, Callable[[Sequence[Run], Path], Path | None]] = {
    "outputs": plot_outputs, "errors": plot_errors, "controls": plot_controls,
    "sigma": plot_sigma, "disturbance": plot_disturbance, "compensation": plot_compensation,
    "lateness": plot_lateness,
}


def plot_runs(runs: Sequence[Run], out_dir: str | Path) -> list[Path]:
    """Write every applicable plot of ``runs`` as ``out_dir/<name>.png``.

    Parameters
    ----------
    runs
        One or more loaded runs; their ``label`` names the lines.
    out_dir
        Created if missing.

    Returns
    -------
    list of Path
        The files written, in :data:`PLOTS` order; plots without data (no sliding variable,
        no lateness offline) are skipped.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [f(runs, out_dir / f"{name}.png") for name, f in PLOTS.items()]
    return [p for p in written if p is not None]
