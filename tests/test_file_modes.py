"""Files dajax writes get the permissions of the user's umask, as any program's would (the
atomic writes go through a private temporary file first)."""

import os
import stat

import numpy as np
import pytest

from dajax import plot
from dajax.runs import write_arrays, write_history_csv, write_json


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
