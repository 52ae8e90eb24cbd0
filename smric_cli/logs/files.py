"""Log files on disk: the atomic Parquet finalisation every log goes through, and reading journals.

A log becomes visible only whole: it is written to ``.<name>.tmp`` in the same folder, fsync'd,
renamed over ``<name>`` (atomic on POSIX) and the folder fsync'd, so a crash at any moment leaves
either the old state or the complete new file, never half a file under the final name.

A journal is an Arrow IPC *stream* (``<name>.arrows``): the schema message first (with the units
and the JSON metadata block), then one record batch per writer flush.  A process killed mid-write
leaves a partial last message; :func:`read_stream` returns every complete batch before it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import pyarrow as pa
import pyarrow.parquet as pq

#: First bytes of an Arrow IPC stream message (the continuation marker) and of a Parquet file.
IPC_MAGIC = b"\xff\xff\xff\xff"
PARQUET_MAGIC = b"PAR1"
#: Rows per Parquet row group when finalising (bounded memory for long runs, few groups for readers).
ROW_GROUP_ROWS = 1 << 16


def fsync_dir(folder: Path) -> None:
    """Make a rename or unlink in ``folder`` durable (no-op where directories cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some filesystems refuse fsync on directories; the rename itself is still atomic
    finally:
        os.close(fd)


def write_parquet(batches: Iterable[pa.RecordBatch], schema: pa.Schema, path: str | Path) -> tuple[Path, int]:
    """Write ``batches`` under ``schema`` to ``path`` (zstd) via a temporary file and an atomic rename.

    The batches may carry another schema's metadata (a journal's); their columns are what counts.

    Returns
    -------
    path, rows
        The file written and the number of rows in it.

    Raises
    ------
    OSError
        Writing failed (the temporary file is removed; an existing ``path`` is untouched).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    rows = 0
    try:
        with pq.ParquetWriter(tmp, schema, compression="zstd") as writer:
            chunk: list[pa.RecordBatch] = []
            pending = 0
            for batch in batches:
                if batch.num_rows == 0:
                    continue
                chunk.append(batch)
                pending += batch.num_rows
                if pending >= ROW_GROUP_ROWS:
                    writer.write_table(pa.Table.from_batches(chunk, schema=schema), row_group_size=ROW_GROUP_ROWS)
                    rows, chunk, pending = rows + pending, [], 0
            if pending or rows == 0:  # a log with no rows still gets its schema and metadata
                writer.write_table(pa.Table.from_batches(chunk, schema=schema), row_group_size=ROW_GROUP_ROWS)
                rows += pending
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)
    return path, rows


@dataclass
class StreamContents:
    """What :func:`read_stream` found in a journal.

    Attributes
    ----------
    schema
        The journal's schema (field units and the metadata block included).
    batches
        Every complete record batch, in order.
    rows
        Rows in ``batches``.
    damage
        ``""`` for a stream that ends cleanly (end-of-stream marker or a batch boundary), else what
        was wrong with the end (a truncated last batch, typically).
    """

    schema: pa.Schema
    batches: list[pa.RecordBatch] = field(default_factory=list)
    rows: int = 0
    damage: str = ""


class NotAStreamError(ValueError):
    """The file is not an Arrow IPC stream (or is cut inside its schema message)."""


def read_stream(path: str | Path) -> StreamContents:
    """Read every complete batch of an Arrow IPC stream file.

    Raises
    ------
    NotAStreamError
        The file does not start like an Arrow IPC stream, or ends inside the schema message.
    OSError
        The file cannot be opened.
    """
    path = Path(path)
    with open(path, "rb") as f:
        head = f.read(4)
        if head == PARQUET_MAGIC:
            raise NotAStreamError("a Parquet file (a finished log), not an Arrow IPC stream journal")
        if head != IPC_MAGIC:
            raise NotAStreamError("not an Arrow IPC stream (wrong first bytes)" if head else "an empty file")
        f.seek(0)
        try:
            reader = pa.ipc.open_stream(f)
        except (pa.ArrowInvalid, OSError) as exc:
            raise NotAStreamError(f"an Arrow IPC stream cut inside its schema ({_first_line(exc)})") from None
        out = StreamContents(schema=reader.schema)
        while True:
            try:
                batch = reader.read_next_batch()
            except StopIteration:
                break
            except (pa.ArrowInvalid, OSError) as exc:
                out.damage = f"the last batch is truncated ({_first_line(exc)})"
                break
            out.batches.append(batch)
            out.rows += batch.num_rows
    return out


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
