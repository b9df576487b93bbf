"""User errors: one base class, one line each, naming the file and the field path.

Everything a user can get wrong (a scene with a typo, an output that exists, a checkpoint
of another run, a plot of a file that lacks a variable) raises a :class:`UserError`. The
CLI prints ``str(error)`` on one line and exits with status 2; nothing else is caught, so
a bug still shows its traceback.
"""

from __future__ import annotations

import unicodedata


def visible(text):
    """``text`` with invisible characters (controls, zero-width and other format
    characters, a byte-order mark) written as escapes, so that a key that only looks
    right can be told from the one it imitates."""
    return "".join(ch if ch == " " or unicodedata.category(ch)[0] not in "CZ"
                   else ch.encode("unicode_escape").decode("ascii") for ch in str(text))


class UserError(ValueError):
    """An input that cannot be used: ``source`` (a file, or "" for the command line),
    ``path`` (a field path such as ``protocol[1].T``, or "") and what is wrong; printed on
    one line, with invisible characters of the path escaped."""

    def __init__(self, source="", path="", message=""):
        self.source, self.path, self.message = str(source or ""), str(path or ""), message
        where = f"{visible(self.source)}: " if self.source else ""
        text = f"{where}{visible(self.path)}: {message}" if self.path else f"{where}{message}"
        super().__init__(" ".join(text.split("\n")))


class SceneError(UserError):
    """A scene that cannot be run (the file, the field path, what is allowed)."""


class OutputError(UserError):
    """An output destination that cannot be written, or that would destroy something."""


class OutputExistsError(OutputError, FileExistsError):
    """The output exists and ``overwrite`` was not given."""

    def __init__(self, path):
        super().__init__(path, "", "exists; pass overwrite (--overwrite) to replace it")


class CheckpointError(UserError):
    """A checkpoint folder that belongs to another run or cannot be read."""


class PlotError(UserError):
    """A Dataset that lacks what the asked-for figure needs."""


class FitError(UserError):
    """Data that cannot be fitted."""


class FieldError(ValueError):
    """Raised by a parameter check with the *field* it concerns, so that the scene layer
    can prefix the field path without parsing the message (see :mod:`glassgrain.schema`)."""

    def __init__(self, field, message):
        self.field, self.message = field, message
        super().__init__(f"{field}: {message}" if field else message)
