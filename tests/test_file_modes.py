"""Files dajax writes get the permissions of the user's umask, as any program's would (the
atomic writes go through a private temporary file first)."""

import os
import stat

import numpy as np
import pytest

from dajax import pictures as plot
from dajax.core import storage as runs
from dajax.core.storage import write_arrays, write_history_csv, write_json


@pytest.fixture(params=[0o022, 0o077, 0o002])
def umask(request):
    old = os.umask(request.param)
    yield request.param
    os.umask(old)


def test_every_kind_of_output_gets_the_umask_s_mode(tmp_path, umask):
    import matplotlib.figure

    paths = [
        write_json(tmp_path / "a.json", {"x": 1.0}),
        write_history_csv(tmp_path / "h.csv", {"cost": np.arange(3.0)}),
        write_arrays(tmp_path / "c.npz", {"x": np.ones(3)}, {"kind": "test"}),
        plot.save_figure(matplotlib.figure.Figure(), tmp_path / "f.png"),
    ]
    for path in paths:
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask, path.name
    assert os.umask(umask) == umask  # (writing left the process's umask as it was)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in paths)


def test_an_interrupted_write_leaves_no_temporary_file(tmp_path):
    """An exception inside an atomic write (a signal's) removes its temporary file, and a
    process about to stop without unwinding (the watchdog's os._exit) removes those of the
    writes in progress; the target is never touched."""
    target = tmp_path / "checkpoint.npz"
    target.write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt):
        with runs.atomic_path(target) as tmp:
            tmp.write_bytes(b"half")
            raise KeyboardInterrupt
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.npz"]
    with runs.atomic_path(tmp_path / "a.json") as tmp:
        tmp.write_bytes(b"{")
        assert tmp in runs._IN_FLIGHT and tmp.exists()
        runs.remove_partial_files()  # (what the watchdog does before os._exit)
        assert not tmp.exists()
        tmp.write_bytes(b"{}")  # (a writer still running: the test's own, to finish)
    assert not runs._IN_FLIGHT and target.read_bytes() == b"old"


def test_a_killed_writer_s_partial_file_is_removed_and_nothing_else(tmp_path):
    """SIGKILL leaves an atomic write's temporary file behind; resuming a run removes such
    files, named as atomic_path names them, and nothing else."""
    with runs.atomic_path(tmp_path / "checkpoint.npz") as tmp:
        left = tmp.name  # (the name an unfinished write has)
    partial = tmp_path / left
    partial.write_bytes(b"PK half")
    with runs.atomic_path(tmp_path / "arms.gif", suffix=".tmp.gif") as tmp:
        gif = tmp_path / tmp.name  # (an animation's writer keeps the extension)
    gif.write_bytes(b"GIF half")
    kept = [
        tmp_path / n for n in ("checkpoint.npz", "arms.gif", ".notes.tmp", ".a.b.0123456789ab.tmpx")
    ]
    for path in kept[1:]:
        path.write_text("mine")
    assert sorted(runs.remove_stale_partial_files(tmp_path)) == sorted([partial, gif])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in kept)
