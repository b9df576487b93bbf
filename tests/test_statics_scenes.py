"""The statics scenes in protocols/ (q-model, continuum model, pile): each validates,
round-trips through its TOML dump, runs small through the CLI into a netCDF file in the
dynamics' conventions, gives a drawn figure, and bad statics input is a user error."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

import glassgrain
from glassgrain import cli, plot
from conftest import STATICS_SCENES

IDS = [p.stem for p in STATICS_SCENES]

# small sizes for the runs (per model kind): fast, still exercising every observable
SMALL = {
    "qmodel": ["--set", "model.width=64", "--set", "model.depth=64", "--set", "run.samples=4"],
    "scalar_continuum": ["--set", "model.width=16.0", "--set", "model.depth=4.0",
                         "--set", "run.samples=4"],
    "scalar_pile": ["--set", "model.dx=0.2"],
}


def _small_args(scene):
    args = list(SMALL[scene.kind])
    if scene.kind == "qmodel":
        # weight_pdf / weight_correlation depths must exist in the shrunken pile
        for i, item in enumerate(scene.table["run"]["observables"]):
            if isinstance(item, dict) and "depths" in item:
                args += ["--set", f"run.observables[{i}].depths=[16, 64]"]
    return args


def test_statics_scenes_are_shipped():
    kinds = {glassgrain.load_scene(p).kind for p in STATICS_SCENES}
    assert kinds == {"qmodel", "scalar_continuum", "scalar_pile"}
    laws = {glassgrain.load_scene(p).table["model"].get("q", {}).get("law")
            for p in STATICS_SCENES}
    assert {"flat", "takayasu"} <= laws


@pytest.mark.parametrize("path", STATICS_SCENES, ids=IDS)
def test_statics_scene_round_trips(path):
    scene = glassgrain.load_scene(path)
    again = glassgrain.loads_scene(scene.to_toml(), str(path))
    assert again == scene
    assert repr(again.model) == repr(scene.model)


@pytest.mark.parametrize("path", STATICS_SCENES, ids=IDS)
def test_statics_scene_runs_small_and_plots(path, tmp_path, capsys):
    scene = glassgrain.load_scene(path)
    out = tmp_path / f"{path.stem}.nc"
    status = cli.main(["run", str(path), "-o", str(out), *_small_args(scene)])
    assert status == 0, capsys.readouterr().err
    with xr.open_dataset(out) as ds:
        ds.load()
    assert ds.attrs["engine"] == "statics" and ds.attrs["model_kind"] == scene.kind
    for key in ("Conventions", "title", "source", "history", "scene", "versions",
                "seed_entropy"):
        assert key in ds.attrs, key
    assert all(isinstance(v, (str, int, float, np.integer, np.floating, np.ndarray))
               for v in ds.attrs.values())
    for name in scene.observables:
        assert name in ds.data_vars, name
        assert ds[name].attrs.get("units") is not None
    fig = plot.figure(ds)
    png = plot.save(fig, tmp_path / f"{path.stem}.png", dpi=50)
    assert png.is_file() and png.stat().st_size > 5000


def test_same_seed_same_weights(tmp_path):
    path = next(p for p in STATICS_SCENES if p.stem == "qmodel_flat")
    runs = []
    for i in range(2):
        ds = glassgrain.run(path, overrides={"model.width": 32, "model.depth": 32,
                                             "run.samples": 3,
                                             "run.observables": ["weight_mean",
                                                                 {"name": "weight_moment",
                                                                  "orders": [2.0]}]})
        runs.append(ds["weight_moment"].values)
    np.testing.assert_array_equal(runs[0], runs[1])


BAD = [
    ("alpha", 'q = { law = "dirichlet", alpha = -1.0 }', "model.q.alpha"),
    ("q_max", 'q = { law = "truncated", q_max = 0.3 }', "model.q.q_max"),
    ("law", 'q = { law = "flatt" }', "model.q"),
    ("width", "width = -4", "model.width"),
    ("neighbours", "neighbours = 5", "model.neighbours"),
    ("typo", "widht = 64", "model.widht"),
]


@pytest.mark.parametrize("name, line, field", BAD, ids=[b[0] for b in BAD])
def test_bad_statics_input_is_a_user_error(name, line, field, tmp_path, capsys):
    src = next(p for p in STATICS_SCENES if p.stem == "qmodel_flat").read_text()
    key = line.split("=", 1)[0].strip()
    lines = [ln for ln in src.splitlines()
             if not (ln.split("=", 1)[0].strip() == key and key in ("q", "width",
                                                                    "neighbours"))]
    text = "\n".join(lines).replace("[model]\n", f"[model]\n{line}\n", 1)
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    out = tmp_path / "out.nc"
    status = cli.main(["run", str(bad), "-o", str(out)])
    err = capsys.readouterr().err
    assert status == 2, err
    assert f"{field}" in err and str(bad) in err and "Traceback" not in err
    assert not out.exists()
