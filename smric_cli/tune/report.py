"""What a tuning run leaves in its folder: the history (Parquet), the best design (TOML), a report.

* ``history.parquet``: one row per candidate evaluation (training and validation), with the parameters
  (``p_<name>``), the objective, the pass count, per-criterion mean margins and failures, the generation,
  the restart and the wall time;
* ``best.toml``: the chosen design, a complete config (``smric sim --config``, ``smric run`` and
  ``smric study ce150 bar`` take it unchanged);
* ``report.md`` with ``convergence.png`` (objective and pass rate on training and validation against
  the evaluations) and ``parameters.png`` (each parameter's trace in its unit coordinate), and the test
  verdict with its Clopper-Pearson 95 % interval; ``test-per-plant.csv``: the test plants, one row each.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from smric_cli.studies.criterion import rate_interval, write_rows
from smric_cli.tune.run import State, Tuner, history_table
from smric_cli.tune.toml import to_toml


def write_history(state: State, out: Path) -> Path:
    import pyarrow.parquet as pq

    path = out / "history.parquet"
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(history_table(state), tmp)
    tmp.replace(path)
    return path


def write_best(tuner: Tuner, command: str) -> Path:
    st = tuner.state
    b = st.best
    header = (f"Written by: {command}\n"
              f"Chosen on validation plants {tuner.settings.seed_text['validation']}: {b['pass']}/{b['plants']} pass, "
              f"objective {b['objective']:.5g} (restart {b['restart']}, generation {b['generation']}).")
    cfg = tuner.best_config()
    cfg["description"] = f"{cfg.get('description', '')} -- tuned by smric tune (seed {tuner.seed})".strip(" -")
    path = tuner.out / "best.toml"
    path.write_text(to_toml(cfg, header), encoding="utf-8")
    return path


def _plot(state: State, tuner: Tuner, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = [r for r in state.history if r["kind"] == "training"]
    va = [r for r in state.history if r["kind"] == "validation"]
    ev = np.array([r["evaluations"] for r in tr]) + np.array([r["candidate"] for r in tr]) + 1
    J = np.array([r["objective"] for r in tr])
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax[0].semilogy(ev, J, ".", ms=2, alpha=0.4, label="training candidates")
    ax[0].semilogy(ev, np.minimum.accumulate(J), "-", label="best training")
    if va:
        ax[0].semilogy([r["evaluations"] for r in va], [r["objective"] for r in va], "o-", label="validation (incumbent)")
    ax[0].set_ylabel("objective J")
    ax[0].legend(fontsize=7)
    best_rate = np.maximum.accumulate(np.array([r["rate"] for r in tr]))
    ax[1].plot(ev, 100 * best_rate, "-", label="best training pass rate")
    if va:
        ax[1].plot([r["evaluations"] for r in va], [100 * r["rate"] for r in va], "o-", label="validation pass rate")
    ax[1].set_ylabel("pass [%]")
    ax[1].set_xlabel("training evaluations")
    ax[1].legend(fontsize=7)
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    p1 = out / "convergence.png"
    fig.savefig(p1, dpi=100)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(8, 4))
    for p in tuner.space.free:
        vals = np.array([r[f"p_{p.name}"] for r in tr])
        ax.plot(ev, [p.encode(v) for v in vals], ".", ms=1.5, label=p.name)
    ax.set_ylabel("unit coordinate (0 = low, 1 = high)")
    ax.set_xlabel("training evaluations")
    ax.legend(fontsize=6, ncol=4)
    fig.tight_layout()
    p2 = out / "parameters.png"
    fig.savefig(p2, dpi=100)
    plt.close(fig)
    return [p1, p2]


def _line(name: str, r: Any) -> str:
    lo, hi = rate_interval(r.n_pass, r.n_plants)
    fails = ", ".join(f"{k} {v}" for k, v in r.fails.items() if v)
    rms = " / ".join(f"{v:.4g}" for v in r.rms_median.values())
    return (f"| {name} | {r.n_pass}/{r.n_plants} | {100 * r.rate:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}] "
            f"| {r.objective:.4g} | {fails or 'none'} | {rms} | {r.tv_median:.3g} |")


def write_report(tuner: Tuner, command: str) -> list[Path]:
    """``report.md`` and its figures, ``test-per-plant.csv``, ``history.parquet`` and ``best.toml``."""
    st, s, out = tuner.state, tuner.settings, tuner.out
    paths = [write_history(st, out), write_best(tuner, command)]
    paths += _plot(st, tuner, out)
    b = st.best
    names = list(tuner.space.decode(b["z"]))
    lines = [f"# smric tune: {s.controller}", "", f"`{command}`", "",
             f"- optimiser: {'CMA-ES (pycma), IPOP restarts' if s.optimizer == 'cma' else 'uniform random search'}; "
             f"budget {s.budget} training evaluations ({st.evaluations} used), {st.validation_evaluations} validation "
             f"evaluations, {st.generation} generations, {st.restart + 1} run(s); executor: {tuner.executor.where}",
             f"- plants: training {s.seed_text['training']} ({len(s.seeds['training'])}), validation "
             f"{s.seed_text['validation']} ({len(s.seeds['validation'])}), test {s.seed_text['test']} "
             f"({len(s.seeds['test'])}, evaluated once, at the end); horizon: training "
             f"{tuner.training_config().get('sim', {}).get('duration', '-')} s, validation and test "
             f"{tuner.cfg.get('sim', {}).get('duration', '-')} s",
             f"- objective: mean over plants of {s.weights.pass_:g} P + {s.weights.tracking:g} E + {s.weights.effort:g} TV "
             f"(softplus temperature {s.weights.temperature:g}); the pass criterion: onset {s.criterion.onset:g} s, "
             f"saturation <= {100 * s.criterion.sat_max:g} %, RMS limits "
             + ", ".join(f"{k} {v:.4g}" for k, v in s.criterion.rms_max.items()),
             "", "## Runs (why each stopped)", ""]
    lines += [f"- restart {x['restart']} at generation {x['generation']}: "
              + "; ".join(f"{k}: {v}" for k, v in x["why"].items()) for x in st.stops]
    lines += ["", "## Validations", "", "| restart | generation | evaluations | validation J | validation pass | training J |",
              "|---|---|---|---|---|---|"]
    lines += [f"| {v['restart']} | {v['generation']} | {v['evaluations']} | {v['objective']:.4g} | "
              f"{v['pass']}/{v['plants']} | {v['train_objective']:.4g} |" for v in st.validations]
    best_vals = tuner.space.decode(b["z"])
    start_vals = tuner.space.read(tuner.cfg)
    lines += ["", f"## Chosen design (best validation objective: restart {b['restart']}, generation {b['generation']})",
              "", "| parameter | start | chosen | bounds |", "|---|---|---|---|"]
    for p in tuner.space.free:
        lines.append(f"| {p.name} | {start_vals[p.name]:.5g} | {best_vals[p.name]:.5g} | "
                     f"[{p.low:g}, {p.high:g}]{' log' if p.log else ''} |")
    del names
    t = st.test
    lines += ["", f"## Test plants {s.seed_text['test']} (evaluated once, after the choice)", "",
              "| design | pass | rate [95 % Clopper-Pearson] | J | failures (plants) | median RMS "
              + " / ".join(s.criterion.rms_max) + " | median TV |", "|---|---|---|---|---|---|---|",
              _line("chosen", t["best"]), _line("start", t["start"]),
              "", "![convergence](convergence.png)", "", "![parameters](parameters.png)", ""]
    md = out / "report.md"
    md.write_text("\n".join(lines), encoding="utf-8")
    csv = out / "test-per-plant.csv"
    write_rows(tuner.test_evaluation("best").rows(), csv)
    return [*paths, md, csv]
