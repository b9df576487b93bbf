"""The test suite's shared scene files, in tests/scenes/ (one .toml per scene, each
opening with a one-line comment saying what it is for).

``name`` is the file's stem, with or without ``.toml``: ``text("glass_trigger")``.
"""

from __future__ import annotations

import pathlib

FOLDER = pathlib.Path(__file__).resolve().parent / "scenes"


def names():
    """The stems of every shared scene file, sorted."""
    return sorted(p.stem for p in FOLDER.glob("*.toml"))


def path(name):
    """The path of the shared scene file ``name``."""
    p = FOLDER / (name if name.endswith(".toml") else f"{name}.toml")
    if not p.is_file():
        raise FileNotFoundError(f"no shared scene {name!r} in {FOLDER} (there are {names()})")
    return p


def text(name, replace=None):
    """The text of the shared scene file ``name``; ``replace`` maps old text to new,
    each old text occurring exactly once in the file (textual one-change variants)."""
    out = path(name).read_text()
    for old, new in (replace or {}).items():
        assert out.count(old) == 1, f"test bug: {old!r} must occur once in the {name} scene"
        out = out.replace(old, new)
    return out
