"""Progress bars: tqdm.auto when it imports, the one-line bar otherwise; silent when the
stream is not a terminal (a batch job's log holds messages, not bar frames)."""

from __future__ import annotations

import builtins
import io

from glassgrain import progress


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_line_bar_draws_on_a_terminal_and_erases_itself():
    stream = _Terminal()
    bar = progress.LineBar(stream)
    bar(0.5, "half way")
    drawn = stream.getvalue()
    assert "50.0%" in drawn and "half way" in drawn and "#" * 15 in drawn
    bar.close()
    assert stream.getvalue().endswith("\r")


def test_line_bar_is_silent_off_a_terminal():
    stream = io.StringIO()
    bar = progress.LineBar(stream)
    bar(0.5, "half way")
    bar.close()
    assert stream.getvalue() == ""


def test_without_tqdm_the_line_bar_is_used(monkeypatch):
    real = builtins.__import__

    def no_tqdm(name, *args, **kwargs):
        if name.startswith("tqdm"):
            raise ImportError(name)
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_tqdm)
    assert isinstance(progress.progress_bar(io.StringIO()), progress.LineBar)
