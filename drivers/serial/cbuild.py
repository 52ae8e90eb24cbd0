"""Compile the C reference device (``device_c/``) with gcc into a per-user cache.

Binaries go to ``$XDG_CACHE_HOME/smric/c`` (default ``~/.cache/smric/c``, created mode 0o700)
named after the target and a hash of the sources and flags, so an edit rebuilds and an
unchanged tree reuses the binary.  The build is written to a temporary name and renamed, so
two processes building at once never run a half-written file.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from smric_cli.errors import SmricError

__all__ = ["CFLAGS", "C_DIR", "TARGETS", "CBuildError", "build", "cache_dir"]

#: The C sources.
C_DIR = Path(__file__).with_name("device_c")
#: Warnings are errors: the reference must stay clean C99.
CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror")
#: target -> sources (the library plus one program).
TARGETS: dict[str, tuple[str, ...]] = {
    "smric_vectors_test": ("smric_proto.c", "smric_vectors_test.c"),
    "smric_serial_bridge": ("smric_proto.c", "smric_serial_bridge.c"),
}


class CBuildError(SmricError, OSError):
    """gcc is missing or the C reference does not compile."""


def cache_dir() -> Path:
    """The per-user binary cache (created 0o700 if missing)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    d = Path(base) / "smric" / "c"
    d.mkdir(parents=True, exist_ok=True, mode=0o700)
    return d


def build(target: str, cc: str = "gcc") -> Path:
    """Path of the compiled ``target``, compiling it first if its sources changed.

    Raises
    ------
    CBuildError
        ``cc`` not found, or the compile failed (gcc's message included).
    """
    if target not in TARGETS:
        raise CBuildError(f"unknown C target {target!r}; known: {', '.join(TARGETS)}")
    compiler = shutil.which(cc)
    if compiler is None:
        raise CBuildError(f"C compiler {cc!r} not found on PATH; install gcc to build the C reference device")
    sources = [C_DIR / s for s in TARGETS[target]]
    h = hashlib.sha256(" ".join(CFLAGS).encode())
    for p in [*sources, C_DIR / "smric_proto.h"]:
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    out = cache_dir() / f"{target}-{h.hexdigest()[:16]}"
    if out.exists():
        return out
    fd, tmp = tempfile.mkstemp(prefix=f".{target}-", dir=out.parent)
    os.close(fd)
    try:
        r = subprocess.run([compiler, *CFLAGS, "-I", str(C_DIR), *map(str, sources), "-o", tmp],
                           capture_output=True, text=True, check=False)
        if r.returncode != 0:
            raise CBuildError(f"compiling {target} failed:\n{r.stderr.strip()}")
        os.chmod(tmp, 0o700)
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out
