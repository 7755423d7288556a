"""``python -m dajax.cli``: the same as the ``dajax`` command."""

from . import console

console()
