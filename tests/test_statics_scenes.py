"""The statics scenes in protocols/ (q-model, continuum model, pile): each validates,
round-trips through its TOML dump, runs small through the CLI into a netCDF file in the
dynamics' conventions on its model's engine, says what its figure needs, gives a drawn
figure, and bad statics input is a user error naming the field path."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

import glassgrain
from glassgrain import cli, plot
from glassgrain.errors import SceneError
from conftest import STATICS_SCENES

IDS = [p.stem for p in STATICS_SCENES]

# the engine each statics kind runs on: Monte Carlo over the disorder, or the
# deterministic pile solver
ENGINE = {"qmodel": "sampler", "scalar_continuum": "sampler", "scalar_pile": "solver"}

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
        for i, request in enumerate(scene.save.observables):
            if hasattr(request.options, "depths"):
                args += ["--set", f"run.observables[{i}].depths=[16, 64]"]
    return args


def test_statics_scenes_are_shipped():
    kinds = {glassgrain.load_scene(p).kind for p in STATICS_SCENES}
    assert kinds == {"qmodel", "scalar_continuum", "scalar_pile"}
    laws = {scene.model.law.TAG for scene in map(glassgrain.load_scene, STATICS_SCENES)
            if scene.kind == "qmodel"}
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
    assert ds.attrs["engine"] == ENGINE[scene.kind] and ds.attrs["model_kind"] == scene.kind
    # the sampled scenes' stream is their seed; the pile draws no random number
    assert ds.attrs["seed_entropy"] == ("none (deterministic)" if scene.kind == "scalar_pile"
                                        else str(scene.run.seed))
    for key in ("Conventions", "title", "source", "history", "scene", "versions",
                "seed_entropy"):
        assert key in ds.attrs, key
    assert all(isinstance(v, (str, int, float, np.integer, np.floating, np.ndarray))
               for v in ds.attrs.values())
    for name in scene.save.names:
        assert name in ds.data_vars, name
        assert ds[name].attrs.get("units") is not None
    # what the figure draws beside the measured weight distribution: the flat law's
    # Gamma(N) limit in 1+1, said by the data (not by the scene's law or file name)
    flat = scene.kind == "qmodel" and scene.model.law.TAG == "flat"
    assert ds.attrs.get("reference_law") == ("gamma" if flat else None)
    if flat:
        n = scene.model.neighbours
        assert ds.attrs["reference_law_shape"] == n
        assert ds.attrs["reference_law_scale"] == 1.0 / n
    parameters = (("law", "neighbours", "dimension", "width", "depth")
                  if scene.kind == "qmodel" else ("D0", "dx"))
    for key in parameters:
        assert key in ds.attrs, key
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


# qmodel_response's observables, edited by each case
OBS = ('"response_mean", { name = "response_sample", count = 2 }, "centroid_var", '
       '"participation"')
BAD_OBSERVABLES = [
    # (scene, replacement of its observables line, field path)
    ("qmodel_response", OBS.replace('"centroid_var"', '{ name = "centroid_var", x0 = 3 }')
     .replace('"response_mean"', '{ name = "response_mean", x0 = 4 }'),
     "run.observables[2].x0"),
    ("qmodel_response", OBS + ', { name = "weights", count = 3 }',
     "run.observables[4].count"),
    ("qmodel_response", OBS.replace('"participation"', '{ name = "participation", '
                                                       'depth0 = 512 }'),
     "run.observables[3].depth0"),
    ("qmodel_response", OBS.replace('"participation"', '{ name = "participation", '
                                                       'x0 = 512 }'),
     "run.observables[3].x0"),
    ("qmodel_flat", '{ name = "weight_pdf", depths = [16, 4096] }',
     "run.observables[0].depths[1]"),
    ("qmodel_flat", '{ name = "weight_correlation" }', "run.observables[0].depths"),
    ("scalar_continuum", '{ name = "response_width", fit_start = 0.5 }, { name = '
                         '"diffusion_renormalised", fit_start = 0.2 }',
     "run.observables[1].fit_start"),
    ("scalar_continuum", '{ name = "weight_mean", x0 = 1.0 }', "run.observables[0].x0"),
    ("scalar_pile", '"profile", "dip"', "run.observables[1].name"),
]


@pytest.mark.parametrize("stem, observables, field", BAD_OBSERVABLES,
                         ids=[f"{b[0]}-{b[2]}" for b in BAD_OBSERVABLES])
def test_bad_statics_observables_name_their_path(stem, observables, field):
    """Options checked against the model (depths <= depth, x0 < width) and across the
    request (the response observables' one overload, one count of kept samples, one fit
    range) are scene errors naming run.observables[i].<option>."""
    path = next(p for p in STATICS_SCENES if p.stem == stem)
    lines = path.read_text().splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("observables"))
    end = next(i for i in range(start, len(lines)) if lines[i].rstrip().endswith("]"))
    text = "\n".join(lines[:start] + [f"observables = [{observables}]"] + lines[end + 1:])
    with pytest.raises(SceneError) as e:
        glassgrain.loads_scene(text, str(path))
    assert e.value.path == field and e.value.source == str(path)


def test_pile_takes_no_samples():
    """The pile is deterministic: run.samples is not one of its keys."""
    path = next(p for p in STATICS_SCENES if p.stem == "scalar_pile")
    with pytest.raises(SceneError) as e:
        glassgrain.load_scene(path, {"run.samples": 3})
    assert e.value.path == "run.samples"
