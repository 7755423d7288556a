"""Progress bars (tqdm.auto behind the ``progress=`` switches): what they write, where, and
that a silent run writes nothing."""

import io

import jax.numpy as jnp
import pytest

import dajax
from dajax.core._progress import Progress


def test_a_bar_counts_to_its_total_with_its_label_and_latest_note():
    out = io.StringIO()
    with Progress(3, "sweep x", stream=out) as bar:
        bar.update(1, "cost 1.5")
        bar.update(2, "cost 0.5")
    text = out.getvalue()
    assert text.endswith("\n")  # closed: the next output starts on a line of its own
    last = text.rstrip("\n").split("\r")[-1]  # what the terminal shows at the end
    assert last.startswith("sweep x") and "3/3" in last and "cost 0.5" in last


def test_a_disabled_bar_writes_nothing():
    out = io.StringIO()
    with Progress(3, "sweep x", enabled=False, stream=out) as bar:
        bar.update(3, "cost 0.5")
    assert out.getvalue() == ""


@pytest.mark.slow
def test_tune_shows_its_bar_on_stderr_only_when_asked(capsys):
    def bowl(gains):  # least at K_pb = 1
        return jnp.sum(jnp.log(gains.K_pb) ** 2)

    start = dajax.paper_gains("critical")
    dajax.tune(bowl, start, steps=2, optimizer=dajax.Adam(), progress="tune bowl")
    shown = capsys.readouterr()
    assert shown.out == ""
    last = shown.err.rstrip("\n").split("\r")[-1]
    assert last.startswith("tune bowl") and "2/2" in last and "cost" in last
    dajax.tune(bowl, start, steps=2, optimizer=dajax.Adam(), progress=False)
    assert capsys.readouterr().err == ""
