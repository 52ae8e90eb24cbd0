"""Write and read smric run logs (Parquet, zstd).

Columns: ``t``, ``tick``, ``lateness``, ``compute_time``, ``ref_<out>``, ``y_<out>``, ``x_<state>``,
``m_<measurement>``, ``xc_<controller state>``, ``u_cmd_<in>``, ``u_<in>``, ``w_<disturbance>``,
the controller's diagnostics by name (``sigma*``, ``dhat*``, ``V``) and ``fault`` (bit flags, see
:data:`FAULTS`).  Schema metadata key ``smric`` holds JSON: the resolved config, plant,
controller, transport, versions and host.  Files are written to a temporary name and renamed, so
a reader never sees half a file.
"""

from __future__ import annotations

import json
import os
import platform
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from smric_cli import __version__
from smric_cli.errors import LogFileError

#: Fault bit flags of the ``fault`` column.
FAULTS = {"non_finite": 1, "overrun": 2, "stale_sensor": 4, "limit": 8}
META_KEY = b"smric"
FORMAT = 1


def versions() -> dict[str, str]:
    """Versions of smric and the libraries that shape its numbers."""
    import numba
    import scipy

    return {"smric": __version__, "python": sys.version.split()[0], "numpy": np.__version__,
            "scipy": scipy.__version__, "numba": numba.__version__, "pyarrow": pa.__version__}


def host() -> dict[str, str]:
    return {"os": platform.platform(), "machine": platform.machine(), "cpus": str(os.cpu_count())}


def response_table(resp: Any) -> pa.Table:
    """The per-tick columns of a :class:`~smric_cli.sim.engine.SimResponse`."""
    plant, law = resp.plant, resp.law
    n = len(resp.t)
    ny = len(plant.outputs)
    cols: dict[str, Any] = {
        "t": resp.t, "tick": np.arange(n, dtype=np.int64),
        "lateness": np.full(n, np.nan), "compute_time": np.full(n, np.nan),
    }
    families = (  # (column prefix, signal names, values with one column per name)
        ("ref_", plant.outputs, resp.ref[:, :ny]), ("y_", plant.outputs, resp.y),
        ("ref_dot_", plant.outputs, resp.ref[:, ny:2 * ny]), ("x_", plant.states, resp.x),
        ("m_", plant.measurements, resp.m), ("xc_", law.states, resp.xc),
        ("u_cmd_", plant.inputs, resp.u_cmd), ("u_", plant.inputs, resp.u),
        ("w_", plant.disturbances, resp.w), ("", law.diagnostics, resp.diag),
    )
    for prefix, names, values in families:
        for i, name in enumerate(names):
            cols[f"{prefix}{name}"] = values[:, i]
    fault = np.zeros(n, dtype=np.int32)
    if not resp.completed and n:
        fault[-1] |= FAULTS["non_finite"]
    cols["fault"] = fault
    return pa.table({k: _column(v) for k, v in cols.items()})


_ARROW_TYPES = {np.dtype(np.float64): pa.float64(), np.dtype(np.int64): pa.int64(), np.dtype(np.int32): pa.int32()}


def _column(values: np.ndarray) -> pa.Array:
    """Zero-copy Arrow column from a numpy array.

    ``pa.array(ndarray)`` imports pandas (0.3 s) to check for pandas input; building from the
    buffer does not, which keeps a whole ``smric sim`` under its 2 s budget.
    """
    arr = np.ascontiguousarray(values)
    return pa.Array.from_buffers(_ARROW_TYPES[arr.dtype], len(arr), [None, pa.py_buffer(arr)])


def run_metadata(resp: Any, config: dict[str, Any], report: dict[str, Any]) -> dict[str, Any]:
    plant, law = resp.plant, resp.law
    return {
        "format": FORMAT,
        "plant": {"name": plant.name, "outputs": list(plant.outputs), "inputs": list(plant.inputs),
                  "states": list(plant.states), "disturbances": list(plant.disturbances),
                  "measurements": list(plant.measurements),
                  "params": dict(zip(plant.params, map(float, resp.scenario.params)))},
        "controller": {"name": law.name, "gains": law.gains, "states": list(law.states),
                       "diagnostics": list(law.diagnostics), "estimates": law.estimates,
                       "period": resp.scenario.period},
        "transport": "offline-sim",
        "sim": {"duration": resp.scenario.duration, "substeps": resp.scenario.substeps,
                "step": resp.scenario.period / resp.scenario.substeps, "compiled": resp.compiled,
                "loop": resp.loop,
                "integrator": "rk4, controller ZOH, forward-Euler controller states"},
        "report": report,
        "completed": resp.completed,
        "message": resp.message,
        "config": config,
        "seed": config.get("seed"),
        "versions": versions(),
        "host": host(),
    }


def write_table(table: pa.Table, meta: dict[str, Any], path: str | Path) -> Path:
    """Write ``table`` with ``meta`` to ``path`` (zstd) via a temporary file and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    table = table.replace_schema_metadata({META_KEY: json.dumps(meta, default=float).encode()})
    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(table, tmp, compression="zstd")
    os.replace(tmp, path)
    return path


def write_run(resp: Any, path: str | Path, config: dict[str, Any], report: dict[str, Any] | None = None) -> Path:
    """Write a simulation response as a run log.

    Parameters
    ----------
    resp
        :class:`~smric_cli.sim.engine.SimResponse`.
    path
        Target ``.parquet`` file.
    config
        The fully resolved config (stored in the metadata).
    report
        Report settings (``onset``, ``residual_from``, ``settle_band``, ``sigma_tol``).
    """
    report = {"onset": 0.0, "residual_from": 8.0, "settle_band": 0.02, "sigma_tol": 1e-3, **(report or {})}
    return write_table(response_table(resp), run_metadata(resp, config, report), path)


def read_run(path: str | Path) -> tuple[pa.Table, dict[str, Any]]:
    """Read a run log; raise :class:`LogFileError` (one line) for anything that is not one."""
    path = Path(path)
    if not path.is_file():
        raise LogFileError(f"{path}: no such file (expected a smric run log, *.parquet)")
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise LogFileError(f"{path}: not a Parquet file ({str(exc).splitlines()[0]})") from None
    raw = (table.schema.metadata or {}).get(META_KEY)
    if raw is None:
        raise LogFileError(f"{path}: a Parquet file, but not a smric run log (no 'smric' metadata)")
    try:
        meta = json.loads(raw)
    except ValueError:
        raise LogFileError(f"{path}: corrupt smric metadata") from None
    return table, meta
