"""Parameter sweeps (glassgrain.ensemble, ``glassgrain sweep``): the combined layout, seeds
independent of the executor (serial, local processes, dask), checkpoint and resume after
a kill, and user errors (exit status 2, nothing left behind)."""

from __future__ import annotations

import concurrent.futures
import json
import multiprocessing
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import xarray as xr

import glassgrain
from glassgrain import checkpoint, cli, ensemble
from glassgrain import rng as rng_mod
from glassgrain.errors import SceneError
from glassgrain.scene import parse_value

import scene_files

ROOT = pathlib.Path(__file__).resolve().parents[1]

# A hold then a staircase; PARAMS swaps in a one-step protocol, so "step" differs in
# length between tasks.
SCENE = scene_files.text("glass_sweep")
ONE_STEP = [{"kind": "hold", "T": 0.7, "duration": 80.0}]
TWO_STEPS = [{"kind": "hold", "T": 0.8, "duration": 50.0},
             {"kind": "staircase", "from": 0.8, "to": 1.6, "n": 3, "duration": 10.0}]
PARAMS = {"model.Tg": [0.9, 1.1], "protocol": [ONE_STEP, TWO_STEPS],
          "run.subsystems": [200, 300]}
DIMS = ("model_Tg", "protocol", "run_subsystems")

# Above Tg, in equilibrium: about 3400 hops per subsystem, ~0.5 s a task at 2000
# subsystems; slow enough to kill a sweep between tasks.
SLOW_SCENE = scene_files.text("glass_slow_hold")
SLOW_PARAMS = ["--param", "protocol[0].T=1.3,1.5,1.7,1.9", "--param",
               "run.subsystems=1600,2000"]


def _write(tmp_path, text=SCENE, name="scene.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    env.setdefault("NUMBA_CACHE_DIR", "/tmp/nbcache_ens")
    return env


def _assert_same(a, b):
    """Identical data, coordinates and attributes, apart from the creation stamp and the
    command line of the process that made them."""
    a, b = a.copy(), b.copy()
    for ds in (a, b):
        ds.attrs.pop("history", None)
        ds.attrs.pop("command_line", None)
    xr.testing.assert_identical(a, b)


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    path = _write(tmp_path_factory.mktemp("serial"))
    return path, ensemble.sweep(glassgrain.load_scene(path), PARAMS)


# -- parsing ------------------------------------------------------------------------------

def test_parse_param():
    assert ensemble.parse_param("model.A0=1,2.5,3") == ("model.A0", [1, 2.5, 3])
    assert ensemble.parse_param("protocol[1].T = 0.5") == ("protocol[1].T", [0.5])
    assert ensemble.parse_param('initial.state=prior,"equilibrium"') == \
        ("initial.state", ["prior", "equilibrium"])
    assert ensemble.parse_param("run.times.values=[1, 2],[3, 4]") == \
        ("run.times.values", [[1, 2], [3, 4]])
    for bad in ("model.A0", "=1,2", "model.A0=", "model.A0=1,,2", "model.A0=[1,2"):
        with pytest.raises(SceneError, match="--param"):
            ensemble.parse_param(bad)
    assert ensemble.dim_name("protocol[1].T") == "protocol_1_T"


# -- layout and seeds -------------------------------------------------------------------

def test_layout_and_padding(serial):
    path, ds = serial
    dims = DIMS
    assert tuple(ds["energy"].dims) == dims + ("replica", "time")
    assert tuple(ds["histogram"].dims) == dims + ("replica", "time", "bin")
    for d, key in zip(dims, PARAMS):
        assert ds[d].attrs["parameter"] == key
    np.testing.assert_array_equal(ds["model_Tg"].values, [0.9, 1.1])
    np.testing.assert_array_equal(ds["run_subsystems"].values, [200, 300])
    # a value that is not a number or a string is labelled by its TOML text
    assert [parse_value(v) for v in ds["protocol"].values] == [ONE_STEP, TWO_STEPS]
    # the one-step protocol's tasks are padded along "step"
    assert ds.sizes["step"] == 2
    one, two = ds.isel(protocol=0), ds.isel(protocol=1)
    assert np.isnan(one["step_start"].values[..., 1]).all()
    assert not np.isnan(two["step_start"].values).any()
    assert (one["step_description"].values[..., 1] == "").all()
    assert (two["step_description"].values[..., 1] != "").all()
    assert "sweep_padding" in ds["step_start"].attrs
    # the drive differs between tasks: a coordinate over the sweep dims; the bin edges do
    # not, and stay as in one run
    assert ds["drive"].dims == dims + ("replica", "time")
    assert set(one["drive"].values.ravel()) == {0.7}
    assert ds["bin_bounds"].dims == ("bin", "nv")
    assert set(ds.coords) >= {"drive", "step_index", "step_description", "time", "replica"}
    # provenance: the base scene, the parameters, the root entropy, each task's scene
    assert ds.attrs["scene"] == glassgrain.load_scene(path).to_toml()
    assert json.loads(ds.attrs["sweep_parameters"]) == PARAMS
    assert ds.attrs["sweep_seed_entropy"] == "7"
    assert ds["task_scene"].shape == (2, 2, 2)
    np.testing.assert_array_equal(ds["task_subsystems"].values.ravel(), [200, 300] * 4)
    assert "versions" in ds.attrs


def test_each_task_rebuilt_alone(serial):
    """Task i is run(scene with its values, rng=child i of the root), nothing else."""
    path, ds = serial
    scene = glassgrain.load_scene(path)
    root = rng_mod.root_sequence(7)
    keys = list(PARAMS)
    for i, combo in [(0, (0.9, ONE_STEP, 200)), (5, (1.1, ONE_STEP, 300)),
                     (7, (1.1, TWO_STEPS, 300))]:
        one = glassgrain.run(scene, overrides=dict(zip(keys, combo)),
                             rng=rng_mod.child_sequence(root, i))
        sel = ds.isel({"model_Tg": PARAMS["model.Tg"].index(combo[0]),
                       "protocol": PARAMS["protocol"].index(combo[1]),
                       "run_subsystems": PARAMS["run.subsystems"].index(combo[2])})
        assert int(sel["task_index"]) == i
        n = one.sizes["step"]
        for name in ("energy", "hops", "histogram", "drive"):
            np.testing.assert_array_equal(sel[name].values, one[name].values)
        np.testing.assert_array_equal(sel["step_start"].values[..., :n],
                                      one["step_start"].values)
        assert sel["task_scene"].item() == one.attrs["scene"]


def test_local_processes_identical(serial):
    """1 worker (in-process) and 2 worker processes, tasks in any order: same data."""
    path, ds = serial
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=ctx) as ex:
        two = ensemble.sweep(glassgrain.load_scene(path), PARAMS, executor=ex)
    _assert_same(ds, two)


def test_dask_identical(serial):
    distributed = pytest.importorskip(
        "distributed", reason="dask.distributed is not installed (pip install "
                              "'glassgrain[dask]')")
    path, ds = serial
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        two = ensemble.sweep(glassgrain.load_scene(path), PARAMS, executor=client)
    _assert_same(ds, two)


def test_cli_sweep_writes_file(tmp_path, serial):
    path, ds = serial
    out = tmp_path / "out.nc"
    argv = ["sweep", str(path), "-o", str(out), "--scheduler", "local:2"]
    for k, v in PARAMS.items():
        argv += ["--param", f"{k}={','.join(ensemble._value_text(x) for x in v)}"]
    assert cli.main(argv) == 0
    _assert_same(xr.load_dataset(out), ds)
    assert not (tmp_path / "out.nc.checkpoint").exists()
    # an existing file is kept unless --overwrite
    stamp = out.stat().st_mtime_ns
    assert cli.main(argv) == 2
    assert out.stat().st_mtime_ns == stamp


# -- kill and resume --------------------------------------------------------------------

def _sweep_args(scene, out):
    return [sys.executable, "-m", "glassgrain.cli", "sweep", str(scene), *SLOW_PARAMS,
            "-o", str(out)]


def test_kill_and_resume(tmp_path):
    scene = _write(tmp_path, SLOW_SCENE)
    ref = tmp_path / "ref.nc"
    assert cli.main(_sweep_args(scene, ref)[3:]) == 0

    out = tmp_path / "killed.nc"
    folder = tmp_path / "killed.nc.checkpoint"
    proc = subprocess.Popen(_sweep_args(scene, out), env=_env(), cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    deadline = time.monotonic() + 60
    try:
        while len(list(folder.glob("task-*.nc"))) < 2:
            assert proc.poll() is None, "the sweep ended before it could be killed"
            assert time.monotonic() < deadline, "no task finished within 60 s"
            time.sleep(0.02)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    done = len(list(folder.glob("task-*.nc")))
    assert 2 <= done < 8 and not out.exists()

    again = subprocess.run(_sweep_args(scene, out), env=_env(), cwd=tmp_path,
                           capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert f"{done} of 8 tasks reused" in again.stderr
    assert not folder.exists()
    _assert_same(xr.load_dataset(out), xr.load_dataset(ref))


# -- user errors --------------------------------------------------------------------------

@pytest.mark.parametrize("param, expect", [
    ("model.Tgg=1,2", ["--param model.Tgg", "model.Tgg", "unknown key"]),
    ("model.Tg=1.0,-1", ["--param model.Tg=-1", "model.Tg"]),
    ("protocol[0].T=0.5,hot", ["--param protocol[0].T=\"hot\"", "protocol[0].T",
                               "number"]),
    ("protocol[4].T=1", ["--param protocol[4].T", "no element 4"]),
    ("model.Tg", ["--param model.Tg", "dotted.key=value1,value2"]),
    ("model.Tg=1,,2", ["--param model.Tg", "empty value"]),
    ("model.Tg=1,1", ["--param model.Tg", "repeats"]),
    ("run.seed=1,2", ["--param run.seed", "cannot be swept"]),
    ("run.replicas=1,2", ["--param run.replicas", "replicas"]),
])
def test_bad_param_exits_2(tmp_path, capsys, param, expect):
    scene = _write(tmp_path)
    out = tmp_path / "out.nc"
    code = cli.main(["sweep", str(scene), "--param", "model.tau0=1,2", "--param", param,
                     "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    for text in expect:
        assert text in err, (text, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.toml"]


def test_combination_named(tmp_path, capsys):
    """Each value is fine alone; the pair (Tg = 1.4, T = 1.2) has no equilibrium."""
    scene = _write(tmp_path)
    code = cli.main(["sweep", str(scene), "--set", "initial.state=\"equilibrium\"",
                     "--set", "initial.T=1.5", "--param", "model.Tg=1.0,1.4",
                     "--param", "initial.T=1.2,1.5", "-o", str(tmp_path / "o.nc")])
    err = capsys.readouterr().err
    assert code == 2
    assert "--param model.Tg=1.4, initial.T=1.2" in err and "initial.T" in err
    assert not (tmp_path / "o.nc.checkpoint").exists()


def test_mismatched_checkpoint_exits_2(tmp_path, capsys):
    scene = _write(tmp_path)
    out = tmp_path / "out.nc"
    folder = tmp_path / "out.nc.checkpoint"
    folder.mkdir()
    other = ensemble.plan(glassgrain.load_scene(scene), {"model.Tg": [0.9, 1.2]})
    (folder / checkpoint.MANIFEST).write_text(json.dumps(other.manifest()))
    before = (folder / checkpoint.MANIFEST).read_text()
    code = cli.main(["sweep", str(scene), "--param", "model.Tg=0.9,1.1", "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert str(folder) in err and "parameters" in err
    assert not out.exists() and (folder / checkpoint.MANIFEST).read_text() == before
    # the same sweep with another seed is another sweep, too
    code = cli.main(["sweep", str(scene), "--param", "model.Tg=0.9,1.2", "--seed", "8",
                     "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "seed_entropy" in err
    # a folder with files but no manifest is not taken for a checkpoint
    (folder / checkpoint.MANIFEST).unlink()
    (folder / "notes.txt").write_text("mine")
    assert cli.main(["sweep", str(scene), "--param", "model.Tg=0.9,1.2",
                     "-o", str(out)]) == 2
    assert "no manifest.json" in capsys.readouterr().err


def test_bad_scheduler(tmp_path, capsys, monkeypatch):
    scene = _write(tmp_path)
    argv = ["sweep", str(scene), "--param", "model.Tg=0.9", "-o", str(tmp_path / "o.nc")]
    assert cli.main(argv + ["--scheduler", "lokal:2"]) == 2
    assert "--scheduler" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "distributed", None)   # as if not installed
    assert cli.main(argv + ["--scheduler", "dask"]) == 2
    err = capsys.readouterr().err
    assert "glassgrain[dask]" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.toml"]


def test_statics_sweep():
    """A statics scene sweeps the same way (samples seeded from child i of the root)."""
    scene = glassgrain.load_scene(ROOT / "protocols" / "qmodel_flat.toml").with_overrides(
        {"model.width": 32, "model.depth": 64, "run.samples": 2,
         "run.observables": ["weight_mean", {"name": "weight_moment", "orders": [2.0]}]})
    ds = ensemble.sweep(scene, {"model.w0": [1.0, 2.0]})
    assert ds["weight_mean"].dims[0] == "model_w0"
    one = glassgrain.run(scene, overrides={"model.w0": 2.0},
                         rng=rng_mod.child_sequence(rng_mod.root_sequence(41), 1))
    for name in one.data_vars:
        np.testing.assert_array_equal(ds[name].sel(model_w0=2.0).values, one[name].values)
