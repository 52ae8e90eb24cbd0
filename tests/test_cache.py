"""The compiled-loop cache: keyed on everything the code depends on, private, never planted."""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = textwrap.dedent("""
    import numpy as np
    from smric_cli.config import build_run, load_config
    from smric_cli.sim.engine import simulate
    cfg, origin = load_config("example")
    cfg["sim"]["duration"] = 0.05
    cfg["controllers"] = {"ismc": {"options": {"switching": "sat", "phi": 100.0}}}
    cfg["plant"]["x0"] = [0.3, -0.2, 0.0, 0.0]
    run = build_run(cfg, origin, "ismc")
    from smric_cli.loopgen import needs_compile
    print("compile" if needs_compile(run.plant, run.law, run.sensor) else "cached")
    r = simulate(run.plant, run.law, run.scenario)
    # a core called straight from Python, as tests/arrays.py does: compiled from the current source
    m = tuple(0.1 * (i + 1) for i in range(len(run.sensor.measurements)))
    u, _ = run.law.core.output(0.0, m, (0.0,) * 6, (0.0,) * len(run.law.states), run.law.record)
    print(repr(float(r.u[-1, 0])), r.loop, repr(float(u[0])), needs_compile(run.plant, run.law, run.sensor))
""")


def _loops(cache: Path) -> list[Path]:
    return sorted((cache / "loops").glob("smric_loop_*.py"))


def _copy_tree(dst: Path) -> Path:
    for pkg in ("smric_cli", "plants", "drivers", "configs"):
        shutil.copytree(ROOT / pkg, dst / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    return dst


def _run(tree: Path, cache: Path, env_extra: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    env = {**{k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}, "PYTHONPATH": str(tree), "SMRIC_CACHE_DIR": str(cache),
           **(env_extra or {})}
    return subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, cwd=tree, timeout=600)


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, (path, old)
    path.write_text(text.replace(old, new, 1))


@pytest.mark.slow
def test_editing_a_callee_changes_every_compiled_path_and_a_help_text_recompiles_nothing(tmp_path: Path) -> None:
    """An edit in another file than the core's (``sat``, ``tau_eq``) changes the loop and the core called
    from Python; an edit to a help text or an error message reuses the compiled loop."""
    tree = _copy_tree(tmp_path / "tree")
    cache = tmp_path / "cache"
    before = _run(tree, cache)
    assert before.returncode == 0, before.stderr
    assert len(_loops(cache)) == 1
    assert before.stdout.split()[0] == "compile" and before.stdout.split()[-1] == "False"  # needs_compile, then not
    _edit(tree / "smric_cli" / "errors.py", '"""', '"""Edited. ')
    _edit(tree / "smric_cli" / "controllers" / "base.py", '"""', '"""Edited. ')
    _edit(tree / "smric_cli" / "cli" / "sim.py", 'help="', 'help="Edited. ')
    same = _run(tree, cache)
    assert same.returncode == 0, same.stderr
    assert same.stdout.split()[0] == "cached" and len(_loops(cache)) == 1  # nothing the code depends on changed
    assert same.stdout.split()[1:] == before.stdout.split()[1:]
    _edit(tree / "smric_cli" / "controllers" / "switching.py",
          "return 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)", "return 1.0 if v > 1.0 else (-1.0 if v < -1.0 else 0.5 * v)")
    _edit(tree / "smric_cli" / "controllers" / "smric_terms.py",
          "alpha * (yref_dd - gam * e - lam * e_dot)", "alpha * (yref_dd + gam * e - lam * e_dot)")
    after = _run(tree, cache)
    assert after.returncode == 0, after.stderr
    b, a = before.stdout.split(), after.stdout.split()
    assert a[0] == "compile"
    assert b[1] != a[1], (before.stdout, after.stdout)  # the generated loop
    assert b[3] != a[3], (before.stdout, after.stdout)  # the core called from Python
    assert len(_loops(cache)) == 2  # a new module, the old one untouched


def test_cache_folder_is_private_and_a_foreign_file_is_never_imported(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from smric_cli import cache

    monkeypatch.setenv("SMRIC_CACHE_DIR", str(tmp_path / "c"))
    folder = cache.folder("loops")
    assert folder == tmp_path / "c" / "loops"
    for d in (tmp_path / "c", folder, folder / "__pycache__"):
        assert (d.stat().st_mode & 0o777) == 0o700
    # a world-writable cache is refused: the loops go to a fresh private folder for this process
    os.chmod(folder, 0o777)
    monkeypatch.setattr(cache, "_NOTICE_GIVEN", set())
    other = cache.folder("loops")
    assert other != folder and (other.stat().st_mode & 0o777) == 0o700
    os.chmod(folder, 0o700)
    os.chmod(folder / "__pycache__", 0o775)  # numba's pickles are loaded from here: the same rule
    assert cache.folder("loops") != folder


def test_planted_module_with_the_right_name_is_replaced_not_imported(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from smric_plants.example import PLANT
    from smric_cli.controllers.example import ISMC
    from smric_cli.loopgen import loader

    monkeypatch.setenv("SMRIC_CACHE_DIR", str(tmp_path / "c"))
    monkeypatch.setattr(loader, "_LOADED", {})  # load from this test's cache folder, not this process's memory
    law = ISMC.build()
    mod = loader.loops_for(PLANT, law, compiled=False)
    path = Path(mod.__file__)
    assert path.is_relative_to(tmp_path)
    loader._LOADED.clear()
    path.write_text("raise SystemExit('planted code ran')\n")
    again = loader.loops_for(PLANT, law, compiled=False)  # content differs from what smric writes: rewritten
    assert hasattr(again, "sampled") and "planted" not in path.read_text()
    loader._LOADED.clear()
    os.chmod(path, 0o666)  # the right content, but anyone could have changed it: not imported as is
    loader.loops_for(PLANT, law, compiled=False)
    assert (path.stat().st_mode & 0o777) == 0o600


def _script(text: str):  # type: ignore[no-untyped-def]
    def build(out: Path) -> None:
        out.write_text(text)
    return build


def test_a_binary_runs_only_as_built_else_it_is_rebuilt(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from smric_cli import cache

    monkeypatch.setenv("SMRIC_CACHE_DIR", str(tmp_path / "c"))
    built: list[int] = []

    def build(out: Path) -> None:
        built.append(1)
        out.write_text("#!/bin/sh\necho built\n")

    exe = cache.binary("tool-0123", build)
    assert exe == tmp_path / "c" / "c" / "tool-0123" and (exe.stat().st_mode & 0o777) == 0o700
    assert cache.binary("tool-0123", build) == exe and len(built) == 1  # verified, reused
    exe.write_text("#!/bin/sh\necho planted\n")  # content that is not what was built
    assert cache.binary("tool-0123", build) == exe and len(built) == 2 and "built" in exe.read_text()
    os.chmod(exe, 0o777)  # writable by others: not run
    cache.binary("tool-0123", build)
    assert len(built) == 3 and (exe.stat().st_mode & 0o777) == 0o700
    exe.unlink()
    exe.symlink_to("/bin/true")  # a symlink is never followed
    cache.binary("tool-0123", build)
    assert len(built) == 4 and not exe.is_symlink()


def test_cache_is_pruned_least_recently_used_first(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from smric_cli import cache

    monkeypatch.setenv("SMRIC_CACHE_DIR", str(tmp_path / "c"))
    monkeypatch.setitem(cache.MAX_ENTRIES, "c", 2)
    for i, stem in enumerate(("a-1", "b-1", "c-1")):
        exe = cache.binary(stem, _script("x" * 1000))
        os.utime(exe, (1000.0 + i, 1000.0 + i))
        os.utime(exe.with_name(exe.name + ".sha256"), (1000.0 + i, 1000.0 + i))
    cache.binary("a-1", _script("x" * 1000))  # used again: now the newest
    assert sorted(e.stem for e in cache.entries("c")) == ["a-1", "c-1"]  # a-1 went when c-1 came, then b-1
    cache.binary("d-1", _script("x" * 1000))
    assert sorted(e.stem for e in cache.entries("c")) == ["a-1", "d-1"]
    monkeypatch.setattr(cache, "MAX_BYTES", 1500)  # the size bound: only the newest entry fits
    cache.binary("e-1", _script("x" * 1000))
    assert [e.stem for e in cache.entries("c")] == ["e-1"]


def test_cache_command_info_and_clear(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from click.testing import CliRunner

    from smric_cli import cache
    from smric_cli.cli.main import cli

    monkeypatch.setenv("SMRIC_CACHE_DIR", str(tmp_path / "c"))
    cache.binary("tool-1", _script("x" * 4096))
    out = CliRunner().invoke(cli, ["cache", "info", "--list"])
    assert out.exit_code == 0, out.output
    assert f"cache: {tmp_path / 'c'}" in out.output and "c: 1 entries" in out.output and "tool-1" in out.output
    out = CliRunner().invoke(cli, ["cache", "clear"])
    assert out.exit_code == 0 and "removed 1 entries" in out.output
    assert cache.entries("c") == []
    assert CliRunner().invoke(cli, ["cache", "info"]).output.count(" 0 entries") == 3  # loops, c, workers


def _build_in_worker(stem: str) -> str:
    """A batch task that makes a cache entry where it runs: in a worker, that worker's own cache."""
    from smric_cli import cache

    return str(cache.binary(stem, _script("w" * 2048)))


def test_cache_info_and_clear_cover_the_batch_workers_caches(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``--workers N`` workers compile into ``<cache>/workers/<slot>``: info counts them, clear empties and
    removes them (issue 14), as real worker processes of the executor made them."""
    from click.testing import CliRunner

    from smric_cli import cache
    from smric_cli.cli.main import cli
    from smric_cli.executor import ProcessExecutor

    root = tmp_path / "c"
    monkeypatch.setenv("SMRIC_CACHE_DIR", str(root))
    cache.binary("tool-1", _script("x" * 4096))
    stems = ["w-1", "w-2", "w-3", "w-4"]
    with ProcessExecutor(2) as ex:
        made = [Path(p) for p in ex.map(_build_in_worker, stems)]
    slots = cache.worker_roots()
    assert 1 <= len(slots) <= 2 and all(p.parent.parent.parent == root / "workers" for p in made), made
    assert sorted(e.stem for e in cache.worker_entries("c")) == stems and [e.stem for e in cache.entries("c")] == ["tool-1"]
    out = CliRunner().invoke(cli, ["cache", "info", "--list"])
    assert out.exit_code == 0, out.output
    assert f"workers: {len(slots)} folders in {root / 'workers'}, 4 entries" in out.output, out.output
    assert all(f"{p.parent.parent.name}/c/{p.name}  " in out.output for p in made), out.output
    out = CliRunner().invoke(cli, ["cache", "clear"])
    assert out.exit_code == 0, out.output
    used = len({p.parent.parent.name for p in made})  # the slots that ran a task (one worker may have run all four)
    assert "removed 5 entries" in out.output and f"4 of them from {used} worker folders" in out.output, out.output
    assert cache.worker_roots() == [] and cache.entries("c") == [] and not any(p.exists() for p in made)
    assert not list((root / "workers").glob("*.lock"))
    assert "workers: 0 folders" in CliRunner().invoke(cli, ["cache", "info"]).output


def test_cache_clear_keeps_the_folder_a_live_worker_holds(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A running worker's slot (its lock held) loses its entries but keeps its folder; ``--kind`` keeps folders."""
    import fcntl

    from smric_cli import cache

    root = tmp_path / "c"
    for slot in ("local-0", "dask-a"):
        monkeypatch.setenv("SMRIC_CACHE_DIR", str(root / "workers" / slot))
        cache.binary(f"tool-{slot}", _script("x" * 100))
    monkeypatch.setenv("SMRIC_CACHE_DIR", str(root))
    held = open(root / "workers" / "local-0.lock", "a")
    fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a live worker of this slot holds it
    try:
        assert [e.slot for e in cache.clear("c")] == ["dask-a", "local-0"]
        assert [p.name for p in cache.worker_roots()] == ["dask-a", "local-0"]  # --kind: entries only
        cache.clear()
        assert [p.name for p in cache.worker_roots()] == ["local-0"]
    finally:
        held.close()
    cache.clear()
    assert cache.worker_roots() == [] and not (root / "workers" / "local-0.lock").exists()


def test_unwritable_cache_runs_uncached_with_one_line_notice(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    env = {**os.environ, "SMRIC_CACHE_DIR": str(blocker / "sub"), "SMRIC_NO_JIT": "1"}
    code = ("from smric_cli import loopgen; from smric_plants.example import PLANT; "
            "from smric_cli.controllers.example import ISMC; m = loopgen.loops_for(PLANT, ISMC.build()); print(m.__file__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr and out.stderr.count("smric: notice: cache") == 1
    assert "smric-loops-" in out.stdout


def _default_run() -> object:
    from smric_cli.config import build_run, load_config

    cfg, origin = load_config("example")
    return build_run(cfg, origin, None)


def _worker_needs_compile(_: int) -> tuple[str, bool]:
    """In a batch worker: its cache root, and whether the default run would compile its loop there."""
    from smric_cli.loopgen import needs_compile

    run = _default_run()
    return os.environ["SMRIC_CACHE_DIR"], needs_compile(run.plant, run.law, run.sensor)  # type: ignore[attr-defined]


def test_a_worker_loads_what_its_parent_compiled_instead_of_compiling_it(tmp_path: Path,
                                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """A worker's own cache folder is seeded from its parent's (modules and numba's files, times kept, so
    numba's index accepts them): a worker compiles only what its parent has not."""
    from smric_cli import cache
    from smric_cli.executor import ProcessExecutor
    from smric_cli.loopgen import needs_compile
    from smric_cli.sim.engine import simulate

    run = _default_run()
    simulate(run.plant, run.law, dataclasses.replace(run.scenario, duration=0.01))  # type: ignore[attr-defined]
    assert not needs_compile(run.plant, run.law, run.sensor)  # type: ignore[attr-defined]
    session = cache.root()
    parent = tmp_path / "c"
    monkeypatch.setenv("SMRIC_CACHE_DIR", str(parent))
    assert cache.entries("loops") == []
    assert cache.seed_loops(session) >= 1 and cache.seed_loops(session) == 0  # once, then nothing is missing
    with ProcessExecutor(1) as ex:
        where, need = ex.map(_worker_needs_compile, [0])[0]
    assert Path(where).parent == parent / "workers" and need is False
    assert all(cache.private(f, want_dir=False) for e in cache.entries("loops", Path(where)) for f in e.files)


def test_two_laws_over_the_same_cores_are_one_module_and_other_cores_are_another() -> None:
    """``ismc`` and ``ric-ismc`` run the same cores (the RIC is in the gains): one loop module, compiled
    once; ``ndob-ismc`` has its own cores, so its own module."""
    from smric_cli.config import build_run, load_config
    from smric_cli.loopgen.key import loop_key
    from smric_cli.loopgen.module import render

    cfg, origin = load_config("example")
    runs = {name: build_run(cfg, origin, name) for name in ("ismc", "ric-ismc", "ndob-ismc")}
    assert runs["ismc"].law.core is runs["ric-ismc"].law.core
    keys = {name: loop_key(render(r.plant, r.law, r.sensor)) for name, r in runs.items()}
    assert keys["ismc"] == keys["ric-ismc"] != keys["ndob-ismc"]
