"""The paper's Fig. 1 claims (SPEC section 2), on our own simulations with the shipped config.

* ismc and ndobc track poorly once the disturbances vary (t >= 8 s);
* ndob-ismc and ric-ismc stay robust;
* ric-ismc is at least as good as ndob-ismc.
"""

from __future__ import annotations

import numpy as np
import pytest

from smric_cli.config import build_run, load_config
from smric_cli.sim.engine import simulate

CONTROLLERS = ("ndobc", "ndob-ismc", "ismc", "ric-ismc")


@pytest.fixture(scope="module")
def results() -> dict[str, dict[str, np.ndarray]]:
    cfg, origin = load_config("example")
    out = {}
    for name in CONTROLLERS:
        run = build_run(cfg, origin, name)
        r = simulate(run.plant, run.law, run.scenario)
        assert r.completed
        e = np.abs(r.y - r.ref[:, :2])
        after4, after8 = r.t >= 4.0, r.t >= 8.0
        out[name] = {"iae": np.trapezoid(e[after4], r.t[after4], axis=0), "residual": e[after8].max(axis=0),
                     "chattering": np.abs(np.diff(r.u, axis=0)).sum(axis=0) / r.t[-1]}
    return out


@pytest.mark.parametrize("metric", ["iae", "residual"])
@pytest.mark.parametrize("output", [0, 1])
def test_ordering(results: dict[str, dict[str, np.ndarray]], metric: str, output: int) -> None:
    v = {name: results[name][metric][output] for name in CONTROLLERS}
    robust = max(v["ndob-ismc"], v["ric-ismc"])
    assert min(v["ismc"], v["ndobc"]) > 2 * robust, v  # "poor" vs "robust": at least a factor 2 apart
    assert v["ric-ismc"] <= v["ndob-ismc"], v


def test_ric_chatters_far_less_than_ndob_ismc(results: dict[str, dict[str, np.ndarray]]) -> None:
    """Same beta = 2: the RIC term takes over what the switching term fights in ndob-ismc."""
    assert np.all(results["ndob-ismc"]["chattering"] > 10 * results["ric-ismc"]["chattering"])
