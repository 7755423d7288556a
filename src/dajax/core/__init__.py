"""The foundation: input checks, pytree helpers, small numerics, files on disk and processes.

Nothing here knows about arms; every other layer may import from it."""
