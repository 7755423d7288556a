"""Progress bars: ``tqdm.auto``, so a notebook gets a widget and a terminal a text bar."""

from __future__ import annotations


class Progress:
    """A tqdm progress bar: ``with Progress(total, "sweep") as bar: bar.update(n, note)``.

    Args:
        total: the number of steps.
        label: the bar's label.
        enabled: False shows nothing at all.
        stream: where it writes (default: stderr).
    """

    def __init__(self, total: int, label: str, enabled: bool = True, stream=None):
        self.bar = None
        if enabled:
            # (imported here: in Jupyter its import picks the widget, or warns that
            # ipywidgets is missing, and a silent run need not hear that)
            from tqdm.auto import tqdm

            self.bar = tqdm(total=max(int(total), 1), desc=label, file=stream)

    def update(self, n: int = 1, note: str = "") -> None:
        """Advance the bar.

        Args:
            n: the steps done.
            note: shown after the counts, when not empty.
        """
        if self.bar is None:
            return
        if note:
            self.bar.set_postfix_str(note, refresh=False)
        self.bar.update(n)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.close()
        return False
