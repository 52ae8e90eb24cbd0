"""``smric check CONFIG``: do the configured gains meet Theorem 1's conditions (44), (45)?

CONFIG is a TOML path or the name of a file shipped in the ``configs`` package (``.toml`` optional).
Its ``[check]`` table::

    n = 2                  # number of sliding variables
    rho = 25.0             # disturbance magnitude of Assumption 1 (40)
    beta = 1.0             # reaching rate of (45)
    eta2 = [2.0, 2.0]      # switching gain: a number or one per axis
    k1 = 0.0               # optional, in [0, 1)
    k2 = 0.0               # optional, in [0, 1)
    sigma0 = 1.0           # ||sigma(0)||, or sigma(0) as a list, for the reaching bound (59)
    eta1 = [50.0, 50.0]    # static per-axis gains, an n x n matrix, or a filter table:
    # eta1 = {type = "ric-lead", a = [...], T = [...], kappa = 0.3333}    # K(s)/(a s), SPEC 4
    # eta1 = {type = "tf", num = [[...], ...], den = [[...], ...]}        # one TF per axis
    # eta1 = {type = "first-order-q", T = [...]}                          # static 1/T_Q
    Lambda = [5.0, 7.0]    # optional diagonal surface gains (73): adds a Hurwitz check
    Gamma = [4.0, 6.0]
    description = "..."    # optional

Exit status: 0 when every condition holds, 1 when one fails, 2 for a bad config.
"""

from __future__ import annotations

import importlib.resources
import tomllib
from pathlib import Path
from typing import Any

import click

from smric_cli.controllers.filters import LTIFilter, StaticGain, first_order_q, ric_lead_eta1
from smric_cli.errors import ConfigError
from smric_cli.validate import number
from smric_cli.theorem import TheoremCheck, check_theorem

_REQUIRED = ("n", "rho", "beta", "eta1", "eta2", "sigma0")
_OPTIONAL = ("k1", "k2", "Lambda", "Gamma", "description")
_FILTERS = {"ric-lead": ({"a", "T"}, {"kappa", "method"}),
            "tf": ({"num", "den"}, {"method"}),
            "first-order-q": ({"T"}, set())}


def load_config(name: str) -> tuple[dict[str, Any], str]:
    """Read CONFIG as a path, else as ``configs/<name>[.toml]``; returns the TOML and its label."""
    path = Path(name)
    if path.is_file():
        text, label = path.read_bytes(), str(path)
    else:
        stem = name if name.endswith(".toml") else f"{name}.toml"
        res = importlib.resources.files("configs").joinpath(stem)
        if "/" in name or "\\" in name or not res.is_file():
            shipped = sorted(p.name[:-5] for p in importlib.resources.files("configs").iterdir()
                             if p.name.startswith("check") and p.name.endswith(".toml"))
            raise ConfigError(f"no such file, and no shipped config of that name; shipped: {', '.join(shipped)}",
                              name)
        text, label = res.read_bytes(), f"configs/{stem}"
    try:
        return tomllib.loads(text.decode("utf-8")), label
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"not valid TOML: {exc}", label) from None


def _number(v: Any, where: str, *, nonneg: bool = True, below_one: bool = False) -> float:
    return number(v, where, nonneg=nonneg, below_one=below_one)


def _numbers(v: Any, where: str, n: int, *, positive: bool = False, nonneg: bool = True) -> list[float]:
    if not isinstance(v, list):
        raise ConfigError(f"expected a list of {n} numbers, got {v!r}", where)
    if len(v) != n:
        raise ConfigError(f"expected {n} values (n = {n}), got {len(v)}", where)
    out = [_number(x, f"{where}[{i}]", nonneg=nonneg) for i, x in enumerate(v)]
    if positive and any(x <= 0 for x in out):
        raise ConfigError(f"every value must be > 0, got {out}", where)
    return out


def _per_axis(v: Any, where: str, n: int, nonneg: bool = True) -> list[float]:
    if isinstance(v, list):
        return _numbers(v, where, n, nonneg=nonneg)
    return [_number(v, where)]


def _eta1(v: Any, where: str, n: int) -> StaticGain | LTIFilter:
    if isinstance(v, list):
        if v and all(isinstance(row, list) for row in v):
            if len(v) != n:
                raise ConfigError(f"a matrix eta1 needs {n} rows (n = {n}), got {len(v)}", where)
            rows = [_numbers(row, f"{where}[{i}]", n, nonneg=False) for i, row in enumerate(v)]
            return StaticGain(rows)
        return StaticGain.diagonal(_numbers(v, where, n))
    if not isinstance(v, dict):
        raise ConfigError("expected a list of per-axis gains, an n x n matrix or a filter table "
                          f"with type = {' | '.join(_FILTERS)}", where)
    kind = v.get("type")
    if kind not in _FILTERS:
        raise ConfigError(f"unknown eta1 type {kind!r}; known: {', '.join(_FILTERS)}", f"{where}.type")
    required, optional = _FILTERS[kind]
    extra = sorted(set(v) - required - optional - {"type"})
    if extra:
        raise ConfigError(f"unknown key(s) {', '.join(extra)}; allowed: "
                          f"{', '.join(sorted(required | optional | {'type'}))}", where)
    missing = sorted(required - set(v))
    if missing:
        raise ConfigError(f"{kind} needs {', '.join(missing)}", where)
    method = v.get("method", "bilinear")
    if method not in ("bilinear", "zoh", "foh", "euler", "backward_diff"):
        raise ConfigError(f"unknown discretisation {method!r}; use bilinear, zoh, foh, euler or backward_diff",
                          f"{where}.method")
    if kind == "ric-lead":
        a = _numbers(v["a"], f"{where}.a", n, positive=True)
        T = _numbers(v["T"], f"{where}.T", n, positive=True)
        kappa = _number(v.get("kappa", 1.0 / 3.0), f"{where}.kappa")
        if not 0 < kappa < 1:
            raise ConfigError(f"must be in (0, 1), got {kappa}", f"{where}.kappa")
        return ric_lead_eta1(a, T, kappa, method=method)
    if kind == "first-order-q":
        return first_order_q(_numbers(v["T"], f"{where}.T", n, positive=True))
    tfs = []
    for part in ("num", "den"):
        if not isinstance(v[part], list) or len(v[part]) != n:
            raise ConfigError(f"expected {n} coefficient lists (one per axis)", f"{where}.{part}")
    for i, (num, den) in enumerate(zip(v["num"], v["den"])):
        nn = _coeffs(num, f"{where}.num[{i}]")
        dd = _coeffs(den, f"{where}.den[{i}]")
        if len(nn) > len(dd):
            raise ConfigError("improper transfer function (numerator degree > denominator): not causal",
                              f"{where}.num[{i}]")
        if dd[0] == 0:
            raise ConfigError("leading denominator coefficient must be non-zero", f"{where}.den[{i}]")
        tfs.append((nn, dd))
    return LTIFilter(tfs, method=method)


def _coeffs(v: Any, where: str) -> list[float]:
    if not isinstance(v, list) or not v:
        raise ConfigError("expected a non-empty list of coefficients (highest power first)", where)
    return [_number(x, f"{where}[{i}]", nonneg=False) for i, x in enumerate(v)]


def parse_check(doc: dict[str, Any], label: str) -> dict[str, Any]:
    """Validate a check config; returns the keyword arguments of :func:`check_theorem`.

    Raises
    ------
    ConfigError
        Unknown or missing key, wrong type, non-finite or negative number, ``n`` mismatch.
    """
    extra = sorted(set(doc) - {"check"})
    if extra:
        raise ConfigError(f"unknown table(s) {', '.join(extra)}; a check config has only [check]", label)
    table = doc.get("check")
    if not isinstance(table, dict):
        raise ConfigError("missing the [check] table", label)
    w = f"{label}:check"
    unknown = sorted(set(table) - set(_REQUIRED) - set(_OPTIONAL))
    if unknown:
        raise ConfigError(f"unknown key(s) {', '.join(unknown)}; allowed: {', '.join(_REQUIRED + _OPTIONAL)}", w)
    missing = [k for k in _REQUIRED if k not in table]
    if missing:
        raise ConfigError(f"missing key(s) {', '.join(missing)}", w)
    n = table["n"]
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError(f"must be an integer >= 1, got {n!r}", f"{w}.n")
    if "description" in table and not isinstance(table["description"], str):
        raise ConfigError("must be a string", f"{w}.description")
    out: dict[str, Any] = {
        "n": n,
        "rho": _number(table["rho"], f"{w}.rho"),
        "beta": _number(table["beta"], f"{w}.beta"),
        "eta2": _per_axis(table["eta2"], f"{w}.eta2", n),
        "eta1": _eta1(table["eta1"], f"{w}.eta1", n),
        "k1": _number(table.get("k1", 0.0), f"{w}.k1", below_one=True),
        "k2": _number(table.get("k2", 0.0), f"{w}.k2", below_one=True),
        "sigma0": _per_axis(table["sigma0"], f"{w}.sigma0", n, nonneg=False) if isinstance(table["sigma0"], list)
        else _number(table["sigma0"], f"{w}.sigma0"),
    }
    if ("Lambda" in table) != ("Gamma" in table):
        raise ConfigError("give both Lambda and Gamma, or neither", w)
    if "Lambda" in table:
        out["Lambda"] = _numbers(table["Lambda"], f"{w}.Lambda", n)
        out["Gamma"] = _numbers(table["Gamma"], f"{w}.Gamma", n)
    return out


def run_check(name: str) -> tuple[TheoremCheck, str]:
    """Load, validate and check CONFIG; returns the result and the config's label."""
    doc, label = load_config(name)
    return check_theorem(**parse_check(doc, label)), label


@click.command("check")
@click.argument("config")
@click.pass_context
def check(ctx: click.Context, config: str) -> None:
    """Check Theorem 1's conditions (44), (45), Corollary 1 (62) and the reaching bound for CONFIG.

    CONFIG is a TOML file or a shipped config name (e.g. check-ce150-paper).  Exits 1 when a
    condition fails.
    """
    result, label = run_check(config)
    click.echo(f"config: {label}")
    click.echo(result.render())
    if not result.ok:
        ctx.exit(1)
