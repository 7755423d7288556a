"""The persistent compilation cache: a program compiled once is loaded by a later process, a
changed program gets an entry of its own, the folder stays bounded, importing dajax turns
nothing on, and the command line uses the cache unless told not to."""

import os
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import dajax
from dajax.core.compile_cache import default_folder, prune

#: One process: turn the cache on in the folder argv[1], compile sin(x) * argv[2] + 1, and
#: print its value and the cache hits JAX reported.
PROGRAM = textwrap.dedent(
    """
    import json, sys
    import jax, jax.numpy as jnp
    import dajax
    hits = []
    jax.monitoring.register_event_listener(
        lambda name, **kw: hits.append(name) if name.endswith("cache_hits") else None
    )
    dajax.use_compilation_cache(sys.argv[1])
    C = float(sys.argv[2])
    f = jax.jit(lambda x: jnp.sin(x) * C + 1.0)
    print(json.dumps({"value": float(f(jnp.float32(0.5))), "hits": len(hits)}))
    """
)


def _env():
    """The environment of a fresh process, without the suite's own cache settings."""
    drop = ("JAX_COMPILATION_CACHE_DIR", "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS")
    return {k: v for k, v in os.environ.items() if k not in drop}


def _run(folder, constant) -> dict:
    import json

    proc = subprocess.run(
        [sys.executable, "-c", PROGRAM, str(folder), str(constant)],
        capture_output=True, text=True, env=_env(), timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _entries(folder, prefix="jit__lambda") -> int:
    return sum(p.name.startswith(prefix) for p in folder.iterdir())


def test_a_program_is_loaded_by_a_later_process_and_a_changed_one_compiles_its_own(tmp_path):
    """(How the key was checked: the same lambda, at the same source line, with another
    constant is another program, and JAX gives it another entry rather than the first's.)"""
    first = _run(tmp_path, 1.0)
    assert first["hits"] == 0 and _entries(tmp_path) == 1
    again = _run(tmp_path, 1.0)
    assert again["hits"] >= 1 and again["value"] == first["value"]
    assert _entries(tmp_path) == 1  # (loaded, not compiled and written again)
    changed = _run(tmp_path, 2.0)
    assert _entries(tmp_path) == 2
    assert changed["value"] == pytest.approx(2.0 * (first["value"] - 1.0) + 1.0, rel=1e-6)


def test_prune_drops_the_least_recently_used_down_to_half_the_bound(tmp_path):
    now = time.time()
    for i in range(6):  # 6 entries of 100 bytes, entry 0 the oldest
        path = tmp_path / f"jit_f-{i}-cache"
        path.write_bytes(b"x" * 100)
        os.utime(path, (now - 100 + i, now - 100 + i))
    mine = tmp_path / "notes.txt"  # (not JAX's: never counted, never deleted)
    mine.write_bytes(b"x" * 1000)
    os.utime(mine, (now - 1000, now - 1000))
    assert prune(tmp_path, 600) == 0 and len(list(tmp_path.iterdir())) == 7
    assert prune(tmp_path, 500) == 400  # (down to 250 bytes or less: four entries go)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "jit_f-4-cache", "jit_f-5-cache", "notes.txt"
    ]  # fmt: skip


def test_the_default_folder_is_the_users_cache_folder(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert default_folder() == tmp_path / "dajax" / "jax"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert str(default_folder()).endswith(os.path.join(".cache", "dajax", "jax"))


def test_bad_arguments_are_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match="max_bytes must be an integer > 0, got 0"):
        dajax.use_compilation_cache(tmp_path, max_bytes=0)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    with pytest.raises(ValueError, match="compilation cache folder .*a_file/cache"):
        dajax.use_compilation_cache(blocker / "cache")


def test_importing_dajax_turns_no_cache_on():
    script = (
        "import jax, dajax; c = jax.config; "
        "print(c.jax_compilation_cache_dir, c.jax_persistent_cache_min_compile_time_secs)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=_env(), timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["None", "1.0"]


@pytest.mark.slow
def test_the_command_line_caches_unless_told_not_to(tmp_path):
    command = "simulate --horizon 0.05 --motion-time 0.05 --no-animation --case critical"
    runs = {"on": ([], "on"), "flag": (["--no-compilation-cache"], "flag"), "env": ([], "off")}
    for label, (flags, setting) in runs.items():
        folder = tmp_path / label
        env = {**_env(), "DAJAX_COMPILATION_CACHE": str(folder) if setting != "off" else "off"}
        proc = subprocess.run(
            [sys.executable, "-m", "dajax.cli", *flags, *command.split(), "--out", str(tmp_path / f"run_{label}")],
            capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path,
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        cached = folder.is_dir() and any(folder.iterdir())
        assert cached == (label == "on"), (label, proc.stderr)


#: The short command the tests below run in fresh processes.
SHORT = "simulate --horizon 0.05 --motion-time 0.05 --no-animation --case critical".split()
#: The last line of every command, on stderr: where its time went.
TIME_LINE = re.compile(
    r"dajax simulate: [\d.]+ s: start-up [\d.]+ s, compile or load [\d.]+ s \((\d+) programs"
    r"(: (\d+) loaded from the cache, (\d+) compiled|, no persistent cache)\), "
    r"run [\d.]+ s, write [\d.]+ s"
)


def _command(tmp_path, cache: str, run: str):
    """``dajax simulate`` (SHORT) in a fresh process in ``tmp_path``, with the cache setting
    ``cache``, into the run folder ``tmp_path / run``: (the match of its last line, on stderr,
    and the lines of stderr before it)."""
    env = {**_env(), "DAJAX_COMPILATION_CACHE": cache}
    proc = subprocess.run(
        [sys.executable, "-m", "dajax.cli", *SHORT, "--out", str(tmp_path / run)],
        capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    *said, line = proc.stderr.strip().splitlines()
    match = TIME_LINE.fullmatch(line)
    assert match, proc.stderr
    return match, "\n".join(said)


@pytest.mark.slow
def test_a_command_says_where_its_time_went_and_survives_a_bad_cache(tmp_path):
    cache = tmp_path / "cache"
    first, err = _command(tmp_path, str(cache), "first")
    assert err == "" and int(first[4]) > 0  # (compiled, and written to the cache)
    again, err = _command(tmp_path, str(cache), "again")
    assert err == "" and int(again[3]) > 0 and int(again[4]) == 0  # (all loaded)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["again", "cache", "first"]
    for entry in cache.iterdir():  # a corrupt cache: every entry garbage
        entry.write_bytes(b"not an executable")
    corrupt, err = _command(tmp_path, str(cache), "corrupt")
    assert int(corrupt[3]) == 0 and int(corrupt[4]) > 0  # (compiled again, and rewritten)
    assert len(err.splitlines()) == 1 and "compiled because the compilation cache" in err, err
    blocked = tmp_path / "a_file"
    blocked.write_text("")
    unwritable = [blocked / "cache", Path("/proc/self/fdinfo")]  # (cannot be made; read-only)
    for i, folder in enumerate(f for f in unwritable if f.parent.exists()):
        off, err = _command(tmp_path, str(folder), f"off{i}")
        assert off[2] == ", no persistent cache", off[0]
        assert len(err.splitlines()) == 1 and "compilation cache off for this run" in err, err


def test_the_time_line_counts_nested_compiles_once_and_writing_apart():
    """JAX traces an inner program inside the outer one: their spans count once; writing
    that compiled counts its compiling as compiling."""
    from dajax.cli._timing import Ledger

    ledger = Ledger(0.5)
    ledger.started = time.perf_counter() - 10.0
    ledger.compiling = [
        (ledger.started + a, ledger.started + b) for a, b in [(0, 4), (1, 2), (3, 5)]
    ]
    ledger.writing = [(ledger.started + 4, ledger.started + 6)]
    line = ledger.line("tune")
    assert line.startswith("dajax tune: 10.5 s: start-up 0.5 s, compile or load 5.0 s (0 programs")
    assert line.endswith("run 4.0 s, write 1.0 s")
