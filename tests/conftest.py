"""Shared test fixtures: the shipped scene files, split by what they model."""

import pathlib
import tomllib

ROOT = pathlib.Path(__file__).resolve().parents[1]
ALL_SCENES = sorted((ROOT / "protocols").glob("*.toml"))


def _kind(path):
    return tomllib.loads(path.read_text())["model"]["kind"]


# trap-model (dynamics) scenes, and the statics scenes (q-model, continuum, pile)
DYNAMICS_SCENES = [p for p in ALL_SCENES if _kind(p) == "trap"]
STATICS_SCENES = [p for p in ALL_SCENES if _kind(p) != "trap"]
