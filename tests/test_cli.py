"""``glassgrain run`` and ``glassgrain.run``: the netCDF layout, attributes and provenance
(DESIGN.md, "Outputs"), the overwrite rule, the atomic write, seeds and engine choice."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

import glassgrain
from glassgrain import cli
from glassgrain.output import OutputExistsError, write_netcdf

import scene_files

ROOT = pathlib.Path(__file__).resolve().parents[1]

# Protocol: hold at T = 0.8 for 10, then a staircase 0.8 -> 1.6 in 3 stairs of 5: end 25.
SCENE = scene_files.text("glass_hold_staircase")
TIMES = np.array([0.1, 1.0, 5.0, 9.0, 12.0, 16.0, 21.0, 25.0])
# The drive and protocol step in force at each output time (a time on a stair boundary
# is in the new stair; the end time is in the last stair).
DRIVE = np.array([0.8, 0.8, 0.8, 0.8, 0.8, 1.2, 1.6, 1.6])
STEP = np.array([0, 0, 0, 0, 1, 1, 1, 1])
OBSERVABLES = ("energy", "hops", "activity", "histogram", "correlation")

# Granular scene with only mean observables and engine = "auto".
AUTO_SCENE = scene_files.text("granular_hold")


def _write(tmp_path, text, name="scene.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _no_seed(text):
    assert text.count("seed = 5\n") == 1
    return text.replace("seed = 5\n", "")


def _subprocess_env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    env.setdefault("NUMBA_CACHE_DIR", "/tmp/nbcache_cli")
    return env


def _is_netcdf_attr(v):
    """Strings and numbers (or numeric arrays) only: no bools, None or dicts."""
    if isinstance(v, (bool, np.bool_)) or v is None:
        return False
    if isinstance(v, (str, int, float, np.integer, np.floating)):
        return True
    if isinstance(v, np.ndarray):
        return v.dtype.kind in "iuf"
    return False


def _check_attrs_types(ds):
    bad = {k: type(v).__name__ for k, v in ds.attrs.items() if not _is_netcdf_attr(v)}
    assert not bad, f"global attributes of a type netCDF cannot hold: {bad}"
    for name, var in ds.variables.items():
        bad = {k: type(v).__name__ for k, v in var.attrs.items() if not _is_netcdf_attr(v)}
        assert not bad, f"attributes of {name} of a type netCDF cannot hold: {bad}"


def _check_layout(ds, *, stochastic, replicas=2):
    lead = ("replica",) if stochastic else ()
    if stochastic:
        assert ds.sizes["replica"] == replicas
        np.testing.assert_array_equal(ds["replica"].values, np.arange(replicas))
    else:
        assert "replica" not in ds.dims, f"the master engine has a replica dim: {ds.dims}"
    assert ds.sizes["time"] == len(TIMES)
    np.testing.assert_allclose(ds["time"].values, TIMES)
    for name in OBSERVABLES:
        assert name in ds.data_vars, f"{name} missing: {list(ds.data_vars)}"
        var = ds[name]
        assert isinstance(var.attrs.get("long_name"), str) and var.attrs["long_name"], name
        assert isinstance(var.attrs.get("units"), str) and var.attrs["units"], name
    for name in ("energy", "hops", "activity"):
        assert ds[name].dims == lead + ("time",), (name, ds[name].dims)
    assert ds["histogram"].dims == lead + ("time", "bin")
    assert ds.sizes["bin"] == 5
    assert ds["correlation"].dims == lead + ("t_w", "lag")
    assert ds.sizes["t_w"] == 2 and ds.sizes["lag"] == 3
    # drive and step_index are coordinates along time
    for name in ("drive", "step_index"):
        assert name in ds.coords, f"{name} is not a coordinate: {list(ds.coords)}"
        assert ds[name].dims == lead + ("time",), (name, ds[name].dims)
    np.testing.assert_allclose(ds["drive"].values, np.broadcast_to(DRIVE, ds["drive"].shape))
    np.testing.assert_array_equal(ds["step_index"].values,
                                  np.broadcast_to(STEP, ds["step_index"].shape))
    assert "step_start" in ds.data_vars
    assert ds["step_start"].dims == lead + ("step",)
    np.testing.assert_allclose(ds["step_start"].values,
                               np.broadcast_to([0.0, 10.0], ds["step_start"].shape))
    for name, var in ds.variables.items():
        units = var.attrs.get("units", "")
        assert "since" not in str(units), f"{name} has units {units!r}"
    # the data themselves are sane
    e = ds["energy"].values
    assert np.all(np.isfinite(e)) and np.all(e > 0)
    h = ds["hops"].values
    assert np.all(np.diff(h, axis=-1) >= 0), "cumulative hops decrease"
    hist = ds["histogram"].values
    assert np.all((hist >= 0) & (hist <= 1))
    assert np.all(hist.sum(axis=-1) <= 1 + 1e-9)
    c = ds["correlation"].values
    assert np.all((c >= 0) & (c <= 1 + 1e-12))
    assert np.all(np.diff(c, axis=-1) <= 1e-12), "Pi(t_w + lag, t_w) increases with lag"


def _check_global_attrs(ds, *, engine):
    a = ds.attrs
    assert str(a["Conventions"]).startswith("CF-"), a["Conventions"]
    for key in ("title", "source", "history", "scene", "engine", "versions"):
        assert isinstance(a.get(key), str) and a[key], f"attribute {key} missing or empty"
    assert a["title"] == "small glass scene for the CLI tests"
    assert a["engine"] == engine
    assert engine in a["source"]
    assert "numpy=" in a["versions"] and "xarray=" in a["versions"]
    if engine == "stochastic":
        assert isinstance(a["seed_entropy"], str) and a["seed_entropy"].isdigit(), (
            f"seed_entropy is not a decimal string: {a['seed_entropy']!r}")
    _check_attrs_types(ds)


# -- the netCDF file -------------------------------------------------------------------

def test_run_writes_netcdf_stochastic(tmp_path, capsys):
    scene_path = _write(tmp_path, SCENE)
    out = tmp_path / "out.nc"
    status = cli.main(["run", str(scene_path), "-o", str(out), "--subsystems", "500",
                       "--replicas", "2", "--seed", "17"])
    captured = capsys.readouterr()
    assert status == 0, captured.err
    assert "Traceback" not in captured.err
    assert out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.nc", "scene.toml"], (
        "temporary files left behind")
    with xr.open_dataset(out) as ds:
        ds.load()
    _check_layout(ds, stochastic=True)
    _check_global_attrs(ds, engine="stochastic")
    assert ds.attrs["seed_entropy"] == "17"
    assert int(ds.attrs["subsystems"]) == 500 and int(ds.attrs["replicas"]) == 2
    # The scene attribute is TOML that loads back: the scene that ran, options included.
    scene = glassgrain.loads_scene(ds.attrs["scene"], "from-attrs")
    expected = glassgrain.load_scene(scene_path).with_overrides(
        {"run.subsystems": 500, "run.replicas": 2, "run.seed": 17})
    assert scene.run == expected.run
    assert scene.protocol == expected.protocol and scene.model == expected.model


def test_run_writes_netcdf_master(tmp_path, capsys):
    scene_path = _write(tmp_path, SCENE)
    out = tmp_path / "out.nc"
    status = cli.main(["run", str(scene_path), "-o", str(out), "--engine", "master"])
    captured = capsys.readouterr()
    assert status == 0, captured.err
    with xr.open_dataset(out) as ds:
        ds.load()
    _check_layout(ds, stochastic=False)
    _check_global_attrs(ds, engine="master")
    scene = glassgrain.loads_scene(ds.attrs["scene"], "from-attrs")
    assert scene.run.engine == "master"


def test_run_subprocess_default_output_path(tmp_path):
    """The console entry point, with the output path taken from the scene."""
    scene_path = _write(tmp_path, SCENE)
    proc = subprocess.run([sys.executable, "-m", "glassgrain.cli", "run", str(scene_path),
                           "--subsystems", "200", "--replicas", "1"], cwd=tmp_path,
                          env=_subprocess_env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "cli_glass.nc"
    assert out.exists(), proc.stderr
    with xr.open_dataset(out) as ds:
        assert ds.sizes["replica"] == 1 and ds.sizes["time"] == len(TIMES)
    assert "engine stochastic" in proc.stderr


def test_in_memory_dataset_attrs_are_netcdf_types():
    scene = glassgrain.loads_scene(SCENE, "s.toml")
    for engine in ("stochastic", "master"):
        ds = glassgrain.run(scene, engine=engine, subsystems=200)
        _check_attrs_types(ds)


# -- overwrite -------------------------------------------------------------------------

def test_existing_output_is_kept_without_overwrite(tmp_path, capsys):
    scene_path = _write(tmp_path, SCENE)
    out = tmp_path / "out.nc"
    out.write_bytes(b"precious data")
    status = cli.main(["run", str(scene_path), "-o", str(out), "--subsystems", "200"])
    captured = capsys.readouterr()
    assert status == 2, captured.err
    assert "Traceback" not in captured.err
    assert str(out) in captured.err and "--overwrite" in captured.err, captured.err
    assert out.read_bytes() == b"precious data"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.nc", "scene.toml"]


def test_existing_output_is_replaced_with_overwrite(tmp_path, capsys):
    scene_path = _write(tmp_path, SCENE)
    out = tmp_path / "out.nc"
    out.write_bytes(b"old data")
    status = cli.main(["run", str(scene_path), "-o", str(out), "--subsystems", "200",
                       "--overwrite"])
    captured = capsys.readouterr()
    assert status == 0, captured.err
    assert out.read_bytes() != b"old data"
    with xr.open_dataset(out) as ds:
        assert "energy" in ds
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.nc", "scene.toml"]


def test_write_netcdf_api_refuses_existing(tmp_path):
    ds = glassgrain.run(glassgrain.loads_scene(SCENE), engine="master")
    out = tmp_path / "x.nc"
    out.write_bytes(b"keep")
    with pytest.raises(OutputExistsError):
        write_netcdf(ds, out)
    assert out.read_bytes() == b"keep"
    write_netcdf(ds, out, overwrite=True)
    with xr.open_dataset(out) as back:
        np.testing.assert_allclose(back["energy"].values, ds["energy"].values)


# -- atomic write ----------------------------------------------------------------------

def _failing_to_netcdf(exc):
    def to_netcdf(self, path=None, *args, **kwargs):
        # Leave a partial file at the path asked for, then fail mid-write.
        with open(path, "wb") as f:
            f.write(b"CDF\x01partial")
        raise exc
    return to_netcdf


def test_failed_write_leaves_nothing(tmp_path, monkeypatch, capsys):
    scene_path = _write(tmp_path, SCENE)
    out = tmp_path / "out.nc"
    monkeypatch.setattr(xr.Dataset, "to_netcdf", _failing_to_netcdf(OSError("disk full")))
    # an OS error at write time is a user error: one line naming the file, status 2
    code = cli.main(["run", str(scene_path), "-o", str(out), "--subsystems", "200"])
    err = capsys.readouterr().err
    assert code == 2 and "disk full" in err and str(out) in err and "Traceback" not in err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.toml"], (
        "a partial or temporary file was left behind")


def test_failed_overwrite_keeps_old_file(tmp_path, monkeypatch):
    scene_path = _write(tmp_path, SCENE)
    out = tmp_path / "out.nc"
    out.write_bytes(b"old data")
    monkeypatch.setattr(xr.Dataset, "to_netcdf", _failing_to_netcdf(RuntimeError("boom")))
    with pytest.raises(RuntimeError, match="boom"):
        cli.main(["run", str(scene_path), "-o", str(out), "--subsystems", "200",
                  "--overwrite"])
    assert out.read_bytes() == b"old data"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.nc", "scene.toml"]


def test_interrupted_write_leaves_nothing(tmp_path, monkeypatch, capsys):
    scene_path = _write(tmp_path, SCENE)
    out = tmp_path / "out.nc"
    monkeypatch.setattr(xr.Dataset, "to_netcdf", _failing_to_netcdf(KeyboardInterrupt()))
    status = cli.main(["run", str(scene_path), "-o", str(out), "--subsystems", "200"])
    captured = capsys.readouterr()
    assert status == 130, captured.err
    assert "Traceback" not in captured.err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.toml"]


# -- seeds -----------------------------------------------------------------------------

def _data(ds):
    return {k: ds[k].values for k in ds.data_vars}


def _assert_same_data(a, b):
    assert set(a.data_vars) == set(b.data_vars)
    for k in a.data_vars:
        np.testing.assert_array_equal(a[k].values, b[k].values, err_msg=k)
    for k in ("drive", "step_index"):
        np.testing.assert_array_equal(a[k].values, b[k].values, err_msg=k)


def test_same_seed_same_data():
    scene = glassgrain.loads_scene(SCENE)
    a = glassgrain.run(scene, seed=123, subsystems=300)
    b = glassgrain.run(scene, seed=123, subsystems=300)
    _assert_same_data(a, b)
    assert a.attrs["seed_entropy"] == b.attrs["seed_entropy"] == "123"


def test_different_seed_different_data():
    scene = glassgrain.loads_scene(SCENE)
    a = glassgrain.run(scene, seed=1, subsystems=300)
    b = glassgrain.run(scene, seed=2, subsystems=300)
    for k in ("energy", "hops"):
        assert not np.array_equal(a[k].values, b[k].values), f"{k} does not depend on the seed"


def test_replicas_differ_from_each_other():
    ds = glassgrain.run(glassgrain.loads_scene(SCENE), seed=4, subsystems=300)
    e = ds["energy"].values
    assert not np.array_equal(e[0], e[1]), "both replicas drew the same random numbers"


def test_recorded_seed_reproduces_the_run(tmp_path, capsys):
    """A run without a seed records its entropy; that entropy as --seed reproduces it."""
    scene_path = _write(tmp_path, _no_seed(SCENE))
    first, second = tmp_path / "first.nc", tmp_path / "second.nc"
    assert cli.main(["run", str(scene_path), "-o", str(first), "--subsystems", "300"]) == 0
    with xr.open_dataset(first) as a:
        a.load()
    entropy = a.attrs["seed_entropy"]
    assert isinstance(entropy, str) and entropy.isdigit(), entropy
    assert cli.main(["run", str(scene_path), "-o", str(second), "--subsystems", "300",
                     "--seed", entropy]) == 0
    with xr.open_dataset(second) as b:
        b.load()
    _assert_same_data(a, b)
    assert b.attrs["seed_entropy"] == entropy
    # Through the Python API as well.
    c = glassgrain.run(glassgrain.loads_scene(_no_seed(SCENE)), seed=int(entropy),
                       subsystems=300)
    _assert_same_data(a, c)
    capsys.readouterr()


def test_unseeded_runs_differ():
    scene = glassgrain.loads_scene(_no_seed(SCENE))
    a = glassgrain.run(scene, subsystems=300)
    b = glassgrain.run(scene, subsystems=300)
    assert a.attrs["seed_entropy"] != b.attrs["seed_entropy"]
    assert not np.array_equal(a["energy"].values, b["energy"].values)


def test_replica_does_not_depend_on_replica_count():
    """Replica i's stream is spawned from the root alone (SPEC 7)."""
    scene = glassgrain.loads_scene(SCENE)
    two = glassgrain.run(scene, seed=8, replicas=2, subsystems=300)
    three = glassgrain.run(scene, seed=8, replicas=3, subsystems=300)
    for k in two.data_vars:
        np.testing.assert_array_equal(two[k].values, three[k].isel(replica=slice(0, 2)).values,
                                      err_msg=k)


# -- Python API ------------------------------------------------------------------------

def test_api_run_stochastic_shapes():
    scene = glassgrain.loads_scene(SCENE)
    ds = glassgrain.run(scene, engine="stochastic", replicas=2, subsystems=300)
    assert isinstance(ds, xr.Dataset)
    J = len(TIMES)
    assert ds["energy"].shape == (2, J)
    assert ds["hops"].shape == (2, J)
    assert ds["activity"].shape == (2, J)
    assert ds["histogram"].shape == (2, J, 5)
    assert ds["correlation"].shape == (2, 2, 3)
    assert ds["step_start"].shape == (2, 2)
    assert ds["drive"].shape == (2, J)
    assert int(ds.attrs["subsystems"]) == 300 and int(ds.attrs["replicas"]) == 2
    _check_layout(ds, stochastic=True)
    _check_global_attrs(ds, engine="stochastic")


def test_api_run_master_shapes():
    scene = glassgrain.loads_scene(SCENE)
    ds = glassgrain.run(scene, engine="master")
    assert isinstance(ds, xr.Dataset)
    J = len(TIMES)
    assert "replica" not in ds.dims
    assert ds["energy"].shape == (J,)
    assert ds["histogram"].shape == (J, 5)
    assert ds["correlation"].shape == (2, 3)
    assert ds["step_start"].shape == (2,)
    assert ds["drive"].shape == (J,)
    _check_layout(ds, stochastic=False)
    _check_global_attrs(ds, engine="master")


def test_api_run_accepts_a_path_and_overrides(tmp_path):
    path = _write(tmp_path, SCENE)
    ds = glassgrain.run(str(path), overrides={"protocol[0].T": 0.9}, engine="master")
    np.testing.assert_allclose(ds["drive"].values[:4], 0.9)   # the times in step 0
    np.testing.assert_allclose(ds["drive"].values[4:], DRIVE[4:])
    scene = glassgrain.loads_scene(ds.attrs["scene"])
    assert scene.protocol[0].drive == 0.9


def test_api_run_rejects_unknown_keyword():
    with pytest.raises(TypeError):
        glassgrain.run(glassgrain.loads_scene(SCENE), subsystem=3)


def test_api_run_bad_override_is_scene_error():
    with pytest.raises(glassgrain.SceneError) as info:
        glassgrain.run(glassgrain.loads_scene(SCENE), subsystems=0)
    assert info.value.path == "run.subsystems"


def test_stochastic_and_master_agree_roughly():
    """A loose sanity check (the statistical comparison lives with the kernel tests):
    the replica mean of <E> lies within 6 standard errors of the master equation; the
    standard error is estimated from the spread of 8 replicas."""
    scene = glassgrain.loads_scene(SCENE)
    st = glassgrain.run(scene, engine="stochastic", replicas=8, subsystems=400, seed=31)
    me = glassgrain.run(scene, engine="master")
    e = st["energy"].values
    sem = e.std(axis=0, ddof=1) / np.sqrt(e.shape[0])
    z = (e.mean(axis=0) - me["energy"].values) / sem
    assert np.all(np.abs(z) < 6), f"z-scores {np.round(z, 2)}"


# -- engine = "auto" -------------------------------------------------------------------

def test_auto_engine_is_reported(tmp_path, capsys):
    scene_path = _write(tmp_path, AUTO_SCENE)
    out = tmp_path / "out.nc"
    status = cli.main(["run", str(scene_path), "-o", str(out)])
    captured = capsys.readouterr()
    assert status == 0, captured.err
    engine, reason = glassgrain.choose_engine(glassgrain.load_scene(scene_path))
    assert engine in ("master", "stochastic")
    assert f"engine {engine}" in captured.err, captured.err
    with xr.open_dataset(out) as ds:
        assert ds.attrs["engine"] == engine
        assert ds.attrs["engine_choice"] == reason
        assert "auto" in ds.attrs["engine_choice"]
        assert ("replica" in ds.dims) == (engine == "stochastic")


def test_auto_picks_master_for_means():
    scene = glassgrain.loads_scene(AUTO_SCENE)
    engine, reason = glassgrain.choose_engine(scene)
    assert engine == "master" and "auto" in reason
    ds = glassgrain.run(scene)
    assert ds.attrs["engine"] == "master" and "auto" in ds.attrs["engine_choice"]


def test_auto_engine_shown_by_check(tmp_path, capsys):
    scene_path = _write(tmp_path, AUTO_SCENE)
    assert cli.main(["check", str(scene_path)]) == 0
    assert "engine master" in capsys.readouterr().out


def test_engine_option_overrides_auto(tmp_path, capsys):
    scene_path = _write(tmp_path, AUTO_SCENE)
    out = tmp_path / "out.nc"
    assert cli.main(["run", str(scene_path), "-o", str(out), "--engine", "stochastic"]) == 0
    assert "engine stochastic (as asked)" in capsys.readouterr().err
    with xr.open_dataset(out) as ds:
        assert ds.attrs["engine"] == "stochastic" and ds.sizes["replica"] == 2


# -- errors found while running ---------------------------------------------------------

# The second hold's target lies beyond its equilibrium: the trigger never fires.
LATE_TRIGGER = scene_files.text("glass_late_trigger")


@pytest.mark.parametrize("engine", ["stochastic", "master"])
def test_trigger_that_never_fires_is_a_user_error(tmp_path, capsys, engine):
    """The second hold's target (10) lies beyond its equilibrium (E_eq(1.6) = 8/3): only
    the run finds out. Exit 2, one error naming the file and the step, no output."""
    scene_path = _write(tmp_path, LATE_TRIGGER)
    out = tmp_path / "out.nc"
    status = cli.main(["run", str(scene_path), "-o", str(out), "--engine", engine])
    err = capsys.readouterr().err
    assert status == 2, err
    assert "Traceback" not in err
    assert str(scene_path) in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.toml"]
    assert "protocol[1].until" in err, (
        f"the {engine} engine's error does not name the field path protocol[1].until:\n{err}")


def test_output_folder_that_does_not_exist_is_a_user_error(tmp_path, capsys):
    """-o into a missing folder is the user's mistake like an existing file: exit 2, one
    line naming the path, no traceback (and ideally before the engine runs)."""
    scene_path = _write(tmp_path, SCENE)
    out = tmp_path / "no" / "such" / "folder" / "out.nc"
    try:
        status = cli.main(["run", str(scene_path), "-o", str(out), "--subsystems", "200"])
    except OSError as e:
        pytest.fail(f"glassgrain run -o {out} raised {type(e).__name__}: {e} (a traceback "
                    f"and exit status 1 on the command line) instead of exiting with 2")
    err = capsys.readouterr().err
    assert status == 2, err
    assert "Traceback" not in err and str(out.parent) in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.toml"]
