"""Progress bars for runs and sweeps: :func:`progress_bar`.

A bar is what ``glassgrain.run(progress=...)`` and ``glassgrain.sweep(progress=...)``
call: ``bar(fraction, message)`` with ``fraction`` in [0, 1], then ``bar.close()``.

With tqdm installed (optional, not a dependency of glassgrain) the bar is
``tqdm.auto``'s: a widget in a Jupyter notebook, a text bar with the elapsed time and an
ETA on a terminal. Without it, :class:`LineBar`: one line on a terminal, rewritten in
place. Both are silent when the stream is not a terminal (a batch job's log, a pipe), so
that logs hold messages, not bar frames; a notebook's widget is always shown.
"""

from __future__ import annotations

import sys
import time


class LineBar:
    """A one-line progress bar on a terminal; silent otherwise.

    Parameters
    ----------
    stream : text stream
        Where the bar is drawn (standard error by the CLI).
    """

    # Redraws at most this often (seconds): a bar must not slow down what it reports.
    INTERVAL = 0.2
    WIDTH = 30

    def __init__(self, stream):
        self.stream = stream
        self.live = stream.isatty()
        self.last = 0.0

    def __call__(self, fraction, message):
        now = time.monotonic()
        if not self.live or now - self.last < self.INTERVAL:
            return
        self.last = now
        filled = int(self.WIDTH * min(max(fraction, 0.0), 1.0))
        self.stream.write(f"\r[{'#' * filled}{'.' * (self.WIDTH - filled)}] "
                          f"{100 * fraction:5.1f}%  {message:<40.40}")
        self.stream.flush()

    def close(self):
        """Erase the bar's line."""
        if self.live:
            self.stream.write("\r" + " " * 80 + "\r")
            self.stream.flush()


class TqdmBar:
    """The :class:`LineBar` interface over a tqdm bar of total 1 (the fraction done).

    Parameters
    ----------
    stream : text stream
    tqdm : type
        ``tqdm.auto.tqdm``: the notebook widget or the terminal bar.
    """

    def __init__(self, stream, tqdm):
        # tqdm disables itself on a stream that is not a terminal (disable=None); the
        # notebook widget does not draw on the stream, so it is always enabled
        notebook = any(c.__module__ == "tqdm.notebook" for c in tqdm.__mro__)
        self.bar = tqdm(total=1.0, file=stream, disable=False if notebook else None,
                        bar_format="{percentage:3.0f}%|{bar}| "
                                   "[{elapsed}<{remaining}]{postfix}",
                        leave=False)

    def __call__(self, fraction, message):
        fraction = min(max(float(fraction), 0.0), 1.0)
        self.bar.set_postfix_str(message, refresh=False)
        step = fraction - self.bar.n
        if step >= 0:
            self.bar.update(step)          # redrawn at tqdm's own rate (mininterval)
        else:
            # a restart (a task redone): set the count back, redraw once
            self.bar.n = fraction
            self.bar.refresh()

    def close(self):
        """Close the bar (a terminal bar is erased: ``leave=False``)."""
        self.bar.close()


def progress_bar(stream=None):
    """A progress bar on ``stream``: tqdm's when tqdm is installed, else a
    :class:`LineBar`.

    Parameters
    ----------
    stream : text stream, optional
        Standard error by default.

    Returns
    -------
    TqdmBar or LineBar
        Callable as ``bar(fraction, message)``; call ``bar.close()`` when done.
    """
    stream = sys.stderr if stream is None else stream
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return LineBar(stream)
    return TqdmBar(stream, tqdm)
