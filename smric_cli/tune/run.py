"""A tuning run: CMA-ES (pycma) with IPOP restarts over the training plants, chosen on validation,
tested once; its state saved every generation so that ``--resume`` continues bit for bit.

The loop, per generation: ``ask`` a population of unit points (pycma's ``bounds = [0, 1]``: its
``BoundTransform`` keeps every candidate in the box), evaluate them as executor tasks (blocks of
candidates, all on the same training plants), ``tell`` the objectives, then every ``validate_every``
generations evaluate the run's incumbent (its best training candidate) on the validation plants.
The first generation of the first run holds the start design itself (pycma's ``inject``), as the baseline's
does.  A CMA-ES run ends on one of pycma's stop criteria (``[tune.cma]``: ``tolfun``, ``tolx``,
``tolstagnation``, ...) or when ``patience`` validations in a row did not improve the best validation
objective; then IPOP restarts it from a uniformly drawn point with the population multiplied by
``incpopsize``, until ``restarts`` are used or the budget is.  The design returned is the one with the
best validation objective over all runs; the test plants are evaluated once, at the end, for it and
for the start design, and for nothing else.

The budget counts candidate evaluations on the training plants; validation and test evaluations are
counted apart.  The training plants run ``tune.duration`` seconds when it is set (a shorter horizon that
still holds every kind of transition); validation and test run the config's whole ``sim.duration``.
``optimizer = "random"`` (the baseline) draws each generation uniformly from the box,
with the same generations, plants, validation and choice.

State (``DIR/state.pkl``, written atomically after every generation) holds the pycma object, numpy's
global RNG state (pycma samples from it), this run's own generator, the history and the validations;
``DIR/pending.pkl`` holds the candidates of an interrupted generation that finished.  Resuming loads
both: the generation is asked again from the same state (the same candidates), the finished ones are
taken from ``pending`` and the rest evaluated, so the run continues bit for bit.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from smric_cli.errors import ConfigError
from smric_cli.executor import Executor
from smric_cli.studies.criterion import Evaluation
from smric_cli.tune.objective import Scored, run_task, tasks_for
from smric_cli.tune.settings import Settings
from smric_cli.tune.space import SearchSpace

STATE_VERSION = 1


class Interrupted(Exception):
    """Ctrl-C (or SIGTERM, ``signum``) inside a generation: ``done`` of ``total`` candidates were kept in the
    run's folder."""

    def __init__(self, generation: int, done: int, total: int, signum: int = 2) -> None:
        super().__init__(f"interrupted in generation {generation}: {done} of {total} candidates kept")
        self.generation, self.done, self.total, self.signum = generation, done, total, signum


@dataclass
class State:
    """Everything a run needs to continue (module docstring)."""

    fingerprint: str
    seed: int
    rng: dict[str, Any]
    restart: int = 0
    popsize: int = 0
    es: Any = None
    np_random: Any = None
    generation: int = 0
    gen_in_run: int = 0
    evaluations: int = 0
    validation_evaluations: int = 0
    history: list[dict[str, Any]] = field(default_factory=list)
    validations: list[dict[str, Any]] = field(default_factory=list)
    incumbent: tuple[list[float], float] | None = None  #: this run's best training point and J
    validated: list[float] | None = None                #: the incumbent last validated
    run_best_val: float = float("inf")
    since_improve: int = 0
    best: dict[str, Any] | None = None                  #: best validation over all runs
    stops: list[dict[str, Any]] = field(default_factory=list)
    done: bool = False
    test: dict[str, Any] | None = None
    version: int = STATE_VERSION


def fingerprint(cfg: Mapping[str, Any], settings: Settings, seed: int) -> str:
    """What a resumed run must share with the one that wrote the state."""
    text = json.dumps({"cfg": cfg, "settings": repr(settings), "seed": seed}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _atomic_pickle(obj: Any, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        pickle.dump(obj, f, protocol=pickle.HIGHEST_PROTOCOL)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load_state(out: Path, fp: str) -> State:
    """The state of the run in ``out``; a ConfigError when it is missing or from another run."""
    path = out / "state.pkl"
    if not path.is_file():
        raise ConfigError(f"no tuning state in {out} (state.pkl)", "--resume")
    with open(path, "rb") as f:
        st = pickle.load(f)
    if not isinstance(st, State) or st.version != STATE_VERSION:
        raise ConfigError(f"{path} is not a state this smric writes", "--resume")
    if st.fingerprint != fp:
        raise ConfigError("the config, [tune] table or --seed differ from the run being resumed", "--resume")
    return st


@dataclass
class Tuner:
    """One tuning run of ``space`` under ``settings`` from ``cfg``, writing into ``out``."""

    cfg: Mapping[str, Any]
    space: SearchSpace
    settings: Settings
    seed: int
    out: Path
    executor: Executor
    n_tasks: int = 1
    progress: Callable[[State, int], None] | None = None
    state: State = field(init=False)

    def start(self, resume: bool) -> None:
        fp = fingerprint(self.cfg, self.settings, self.seed)
        self.out.mkdir(parents=True, exist_ok=True)
        if resume:
            self.state = load_state(self.out, fp)
        else:
            self.state = State(fingerprint=fp, seed=self.seed,
                               rng=np.random.default_rng(self.seed).bit_generator.state,
                               popsize=self.settings.popsize)
            self.save()

    # ------------------------------------------------------------------ persistence

    def save(self) -> None:
        _atomic_pickle(self.state, self.out / "state.pkl")
        pending = self.out / "pending.pkl"
        if pending.exists():
            pending.unlink()

    def _pending(self) -> dict[int, Scored]:
        path = self.out / "pending.pkl"
        if not path.is_file():
            return {}
        with open(path, "rb") as f:
            gen, results = pickle.load(f)
        return results if gen == self.state.generation else {}

    # ------------------------------------------------------------------ evaluation

    def training_config(self) -> dict[str, Any]:
        """The config the training plants run: the base config on the training horizon (``tune.duration``)."""
        cfg = dict(self.cfg)
        if self.settings.duration is not None:
            cfg["sim"] = {**dict(cfg.get("sim") or {}), "duration": self.settings.duration}
        return cfg

    def _evaluate(self, points: list[np.ndarray], seeds: tuple[int, ...], keep: bool = False,
                  pending: dict[int, Scored] | None = None, on_done: Callable[[int], None] | None = None,
                  cfg: Mapping[str, Any] | None = None) -> list[Scored]:
        s = self.settings
        results: dict[int, Scored] = dict(pending or {})
        todo = [i for i in range(len(points)) if i not in results]
        if todo:
            n = max(1, min(self.n_tasks, len(todo)))
            tasks = tasks_for(self.cfg if cfg is None else cfg, self.space, [points[i] for i in todo], seeds,
                              s.criterion, s.weights, n, keep)
            from smric_cli.executor import chunks

            blocks = chunks(todo, n)
            try:
                for ti, res in self.executor.imap(run_task, tasks):
                    for i, r in zip(blocks[ti], res):
                        results[i] = r
                    if on_done:
                        on_done(len(res))
            except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM as smric_cli.errors.Terminated
                if pending is not None:  # a training generation: keep what finished
                    _atomic_pickle((self.state.generation, results), self.out / "pending.pkl")
                raise Interrupted(self.state.generation, len(results), len(points),
                                  getattr(exc, "signum", 2)) from None
        return [results[i] for i in range(len(points))]

    def _rows(self, kind: str, points: list[np.ndarray], scored: list[Scored]) -> None:
        st = self.state
        for i, (z, r) in enumerate(zip(points, scored)):
            row: dict[str, Any] = {"kind": kind, "restart": st.restart, "generation": st.generation,
                                   "popsize": st.popsize, "candidate": i, "evaluations": st.evaluations,
                                   **{f"p_{k}": v for k, v in self.space.decode(z).items()},
                                   "objective": r.objective, "pass": r.n_pass, "plants": r.n_plants,
                                   "rate": r.rate,
                                   **{f"margin_{k}": v for k, v in r.margins.items()},
                                   **{f"fail_{k}": v for k, v in r.fails.items()},
                                   **{f"rms_{k}_median": v for k, v in r.rms_median.items()},
                                   "tv_median": r.tv_median, "wall_s": r.wall}
            st.history.append(row)

    # ------------------------------------------------------------------ the loop

    def _new_run(self) -> None:
        import cma

        st, s = self.state, self.settings
        rng = np.random.default_rng()
        rng.bit_generator.state = st.rng
        if st.restart == 0:
            x0 = self.space.encode(self.space.read(self.cfg))
        else:
            x0 = rng.uniform(0.0, 1.0, self.space.dim)
        st.rng = rng.bit_generator.state
        if s.optimizer == "cma":
            opts = {"bounds": [0.0, 1.0], "popsize": st.popsize, "seed": self.seed * 1000 + st.restart + 1,
                    "verbose": -9, "maxfevals": max(1, s.budget - st.evaluations), **dict(s.cma)}
            st.es = cma.CMAEvolutionStrategy(list(x0), s.sigma0, opts)
            if st.restart == 0:  # the start design is a candidate of the first generation (as in the baseline)
                # inject takes a genotype: through the bound transform it comes back as x0 (to the last
                # bits), not as a point moved off the box's edge (which pycma then calls an orphan)
                st.es.inject([list(st.es.boundary_handler.inverse(np.asarray(x0)))], force=True)
            st.np_random = np.random.get_state()
        else:
            st.es = {"x0": list(x0)}
        st.gen_in_run = 0
        st.incumbent = None
        st.validated = None
        st.run_best_val = float("inf")
        st.since_improve = 0

    def _ask(self) -> list[np.ndarray]:
        st, s = self.state, self.settings
        if s.optimizer == "cma":
            np.random.set_state(st.np_random)
            X = [np.asarray(x, dtype=np.float64) for x in st.es.ask()]
            return X
        rng = np.random.default_rng()
        rng.bit_generator.state = st.rng
        X = [rng.uniform(0.0, 1.0, self.space.dim) for _ in range(st.popsize)]
        if st.generation == 0:
            X[0] = np.asarray(st.es["x0"])  # the start design is the baseline's first candidate too
        st.rng = rng.bit_generator.state
        return X

    def _validate_incumbent(self) -> None:
        st = self.state
        if st.incumbent is None or st.validated == st.incumbent[0]:
            st.since_improve += 1
            return
        z = np.asarray(st.incumbent[0])
        (r,) = self._evaluate([z], self.settings.seeds["validation"])
        st.validation_evaluations += 1
        st.validated = list(st.incumbent[0])
        self._rows("validation", [z], [r])
        entry = {"restart": st.restart, "generation": st.generation, "evaluations": st.evaluations,
                 "z": list(z), "objective": r.objective, "pass": r.n_pass, "plants": r.n_plants,
                 "train_objective": st.incumbent[1]}
        st.validations.append(entry)
        if r.objective < st.run_best_val:
            st.run_best_val = r.objective
            st.since_improve = 0
        else:
            st.since_improve += 1
        if st.best is None or r.objective < st.best["objective"]:
            st.best = dict(entry)

    def step(self) -> None:
        """One generation (and its validation, and a restart when the run stops)."""
        st, s = self.state, self.settings
        if st.es is None:
            self._new_run()
        remaining = s.budget - st.evaluations
        X = self._ask()
        full = len(X)
        X = X[:remaining]
        pending = self._pending()
        J = self._evaluate(X, s.seeds["training"], pending=pending,
                           on_done=(lambda n: self.progress(st, n)) if self.progress else None,
                           cfg=self.training_config())
        self._rows("training", X, J)  # "evaluations": those done before this generation
        st.evaluations += len(X)
        objs = [r.objective for r in J]
        if s.optimizer == "cma":
            if len(X) == full:
                st.es.tell([list(x) for x in X], objs)
            st.np_random = np.random.get_state()
        k = int(np.argmin(objs))
        if st.incumbent is None or objs[k] < st.incumbent[1]:
            st.incumbent = (list(X[k]), objs[k])
        st.gen_in_run += 1
        st.generation += 1
        stop = {}
        if s.optimizer == "cma" and len(X) == full:
            stop = {k: str(v) for k, v in st.es.stop().items() if k != "maxfevals"}
        last = st.evaluations >= s.budget
        if st.gen_in_run % s.validate_every == 0 or stop or last:
            try:
                self._validate_incumbent()
            except Interrupted:  # keep this generation's training candidates for the resume
                _atomic_pickle((st.generation - 1, dict(enumerate(J))), self.out / "pending.pkl")
                raise
        if st.since_improve >= s.patience and s.optimizer == "cma":
            stop["validation_patience"] = f"{s.patience} validations without improvement"
        if last:
            st.stops.append({"restart": st.restart, "generation": st.generation, "why": {"budget": "used"}})
            st.done = True
        elif stop:
            st.stops.append({"restart": st.restart, "generation": st.generation, "why": stop})
            if st.restart >= s.restarts:
                st.done = True
            else:
                st.restart += 1
                st.popsize *= s.incpopsize
                st.es = None
        self.save()

    def run(self) -> State:
        """Generations until the budget is used or the restarts are; then the one test evaluation."""
        while not self.state.done:
            self.step()
        if self.state.test is None:
            self.finish()
        return self.state

    def finish(self) -> None:
        """Evaluate the chosen design and the start design once on the test plants."""
        st = self.state
        if st.best is None:  # a budget too small to validate: validate the incumbent now
            st.validated = None
            self._validate_incumbent()
        import time

        from smric_cli.studies.criterion import evaluate
        from smric_cli.tune.objective import score

        s = self.settings
        (best,) = self._evaluate([np.asarray(st.best["z"])], s.seeds["test"], keep=True)
        # The start design exactly as the config states it (not through the unit cube, whose round trip
        # may move a value by an ulp, and the encoders' quantisation can amplify an ulp on a marginal plant).
        t0 = time.perf_counter()
        ev = evaluate(self.space.apply(self.cfg, {}), s.seeds["test"], s.criterion, "tune")
        st.test = {"best": best, "start": score(ev, s.weights, time.perf_counter() - t0, keep=True)}
        self.save()

    def best_config(self) -> dict[str, Any]:
        """The chosen design as a config (every key the base config had, the tuned values written in)."""
        return self.space.apply(self.cfg, self.space.decode(self.state.best["z"]))

    def test_evaluation(self, which: str = "best") -> Evaluation:
        ev = self.state.test[which].evaluation
        assert ev is not None
        return ev


def history_table(state: State) -> Any:
    """The history as an Arrow table (one row per candidate evaluation)."""
    import pyarrow as pa

    return pa.Table.from_pylist(state.history)
