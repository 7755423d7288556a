"""Gains files: the JSON that ``dajax tune`` and ``dajax simulate`` write for each gain set
(``to_dict``'s layout, plus the record of
``dajax.core.storage.gains_record``), read back for a scheme."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..model.gains import Gains


def load_gains(path, scheme: str, force: bool = False, cell_fingerprint: str | None = None):
    """Gains from a JSON file written by ``dajax tune`` or ``simulate`` (``Gains.to_dict``
    layout, plus the record of ``dajax.core.storage.gains_record``), for ``scheme``: gains
    recorded for another scheme are refused unless ``force``; a file without the record (an
    older one) is used with a one-line notice on stderr, and so are gains recorded for
    another system or scenario than ``cell_fingerprint``'s (running them there is a fair
    question to ask, but the user should know)."""
    data = read_gains_file(path)
    try:  # (a bad file: its one error, and no notice)
        gains = Gains.from_dict(data)
    except ValueError as err:
        raise ValueError(f"--gains {path}: {err}") from None
    recorded = data.get("scheme")
    if recorded is None:
        print(
            f"dajax: note: {path} does not say which scheme its gains are for (an older file); "
            f"using them as {scheme} gains",
            file=sys.stderr,
        )
    elif recorded != scheme and not force:
        raise ValueError(
            f"--gains {path}: these gains are for {recorded}, and this run is {scheme} (the "
            f"follower's gains mean other things in other schemes); use --scheme {recorded}, "
            "or --force to run them anyway"
        )
    own = data.get("fingerprint")
    if recorded is not None and cell_fingerprint is not None and own != cell_fingerprint:
        print(
            f"dajax: note: {path} records gains for another system or scenario than "
            "this run's (its fingerprint differs); running them on this one",
            file=sys.stderr,
        )
    return gains


def read_gains_file(path):
    """The JSON of a ``--gains`` file; ``ValueError`` naming the file when it cannot be read."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ValueError(f"--gains {path}: no such file") from None
    except OSError as err:
        raise ValueError(f"--gains {path}: cannot read it ({err.strerror})") from None
    except ValueError as err:  # not JSON, or not text
        raise ValueError(f"--gains {path}: not JSON ({err})") from None
    return data
