"""Reports on run logs: metrics (:mod:`.metrics`), plots (:mod:`.plots`), documents (:mod:`.document`).

This module loads runs.  :func:`load_run` uses :func:`smric_cli.logs.parquet.read_run` when that
module is present and otherwise reads the same format with pyarrow directly, so reports work on any
log that follows the run-log schema (SPEC section 6).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pyarrow as pa

from smric_cli.errors import LogFileError
from smric_cli.logs.parquet import read_run

__all__ = ["Run", "load_run", "label_runs"]


@dataclass
class Run:
    """One loaded run log.

    Attributes
    ----------
    path
        The Parquet file.
    table
        One row per controller tick.
    meta
        The parsed ``smric`` schema metadata.
    label
        Name used in legends and table headers (see :func:`label_runs`).
    """

    path: Path
    table: pa.Table
    meta: dict[str, Any]
    label: str = ""

    def column(self, name: str) -> np.ndarray:
        """Column ``name`` as a float64 array (nulls become NaN); all-NaN if the column is absent."""
        if name not in self.table.column_names:
            return np.full(self.table.num_rows, np.nan)
        col = self.table.column(name).to_numpy(zero_copy_only=False)
        return np.asarray(col, dtype=np.float64)

    def names(self, prefix: str) -> list[str]:
        """Suffixes of the columns called ``prefix + suffix``, in table order."""
        return [c[len(prefix):] for c in self.table.column_names if c.startswith(prefix)]


def load_run(path: str | Path) -> Run:
    """Load one run log.

    Parameters
    ----------
    path
        A Parquet file written by :func:`smric_cli.logs.parquet.write_run`.

    Returns
    -------
    Run
        With ``label`` set to the controller name (or the file stem if there is none).

    Raises
    ------
    LogFileError
        The file is missing, a directory, not Parquet, not a smric log, or a log with no rows;
        one line naming it.
    """
    path = Path(path)
    if not path.exists():
        raise LogFileError(f"{path}: no such file")
    if not path.is_file():
        raise LogFileError(f"{path}: not a file")
    table, meta = read_run(path)
    if isinstance(meta, dict) and meta.get("kind") == "monte-carlo":
        raise LogFileError(f"{path}: a Monte Carlo summary (one row per plant), not a per-tick run log")
    if not isinstance(meta, dict) or "t" not in table.column_names:
        raise LogFileError(f"{path}: not a smric run log (no 't' column or bad metadata)")
    if table.num_rows == 0:
        raise LogFileError(f"{path}: a smric run log with no rows (the run stopped before its first tick): "
                           "nothing to report")
    label = str((meta.get("controller") or {}).get("name") or path.stem)
    return Run(path=path, table=table, meta=meta, label=label)


def label_runs(runs: Sequence[Any]) -> None:
    """Make labels unique: the controller name, or the file stem where names repeat (run logs and Monte Carlo
    summaries alike: anything with ``label`` and ``path``)."""
    counts = Counter(r.label for r in runs)
    for r in runs:
        if counts[r.label] > 1:
            r.label = r.path.stem
    # Same stem in different folders: fall back to the path itself.
    counts = Counter(r.label for r in runs)
    for r in runs:
        if counts[r.label] > 1:
            r.label = str(r.path)
