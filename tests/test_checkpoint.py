"""Checkpoint and resume of a single stochastic run: each replica's state is saved after
every protocol block; a run that dies and is rerun gives the same data as one never
interrupted, and a folder from another run is refused."""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import time
import tomllib

import numpy as np
import pytest
import xarray as xr

import glassgrain
from glassgrain import cli
from glassgrain.checkpoint import CheckpointStore
from glassgrain.engine import run_identity
from glassgrain.scene import dump_toml

ROOT = pathlib.Path(__file__).resolve().parents[1]
KOVACS = ROOT / "protocols" / "kovacs_glass.toml"
SMALL = {"protocol[0].duration": 200.0,
         "run.times": {"log": [1.0, 200.0, 9], "from_step": 1},
         "run.observables": ["energy", "activity"]}


def _data(ds):
    return {v: ds[v].values for v in ds.data_vars}


def _assert_same(a, b):
    assert set(a.data_vars) == set(b.data_vars)
    for v in a.data_vars:
        np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=v)
    for c in ("drive", "step_index", "time_absolute"):
        np.testing.assert_array_equal(a[c].values, b[c].values, err_msg=c)


class Crash(Exception):
    pass


def test_crash_after_some_blocks_then_resume_is_identical(tmp_path, monkeypatch):
    """Kill the run (an exception) after the third save, then rerun from the folder."""
    scene = glassgrain.load_scene(KOVACS)
    kw = dict(engine="stochastic", replicas=3, subsystems=3000, seed=4, overrides=SMALL)
    plain = glassgrain.run(scene, **kw)
    folder = tmp_path / "ck"
    saves = {"n": 0}
    original = CheckpointStore.save_arrays

    def dying_save(self, name, arrays):
        original(self, name, arrays)
        saves["n"] += 1
        if saves["n"] == 3:
            raise Crash
    monkeypatch.setattr(CheckpointStore, "save_arrays", dying_save)
    with pytest.raises(Crash):
        glassgrain.run(scene, checkpoint=folder, **kw)
    monkeypatch.setattr(CheckpointStore, "save_arrays", original)
    assert sorted(os.listdir(folder)) == ["manifest.json", "replica-00000.npz",
                                          "replica-00001.npz"]
    resumed = glassgrain.run(scene, checkpoint=folder, **kw)
    _assert_same(plain, resumed)


def test_unseeded_run_resumes_with_its_recorded_entropy(tmp_path):
    table = tomllib.loads(glassgrain.load_scene(KOVACS).with_overrides(SMALL).to_toml())
    del table["run"]["seed"]
    unseeded = glassgrain.loads_scene(dump_toml(table), "k.toml")
    assert unseeded.run.seed is None
    folder = tmp_path / "ck"
    first = glassgrain.run(unseeded, engine="stochastic", replicas=2, subsystems=1000,
                           checkpoint=folder)
    again = glassgrain.run(unseeded, engine="stochastic", replicas=2, subsystems=1000,
                           checkpoint=folder)
    assert first.attrs["seed_entropy"] == again.attrs["seed_entropy"]
    _assert_same(first, again)


def test_folder_of_another_run_is_refused(tmp_path, capsys):
    out = tmp_path / "k.nc"
    base = ["run", str(KOVACS), "-o", str(out), "--engine", "stochastic", "--replicas", "1",
            "--subsystems", "500", "--set", "protocol[0].duration=50.0",
            "--set", "run.times={log=[1.0, 50.0, 5], from_step=1}", "--checkpoint"]
    folder = pathlib.Path(f"{out}.checkpoint")
    scene = glassgrain.load_scene(KOVACS).with_overrides({"model.Tg": 0.9})
    store = CheckpointStore(folder, run_identity(scene))  # a manifest for another scene
    store.create(store.resume(None))
    status = cli.main(base)
    err = capsys.readouterr().err
    assert status == 2 and "belongs to another run" in err and str(folder) in err
    assert not out.exists()


def test_kill_and_resume_from_the_command_line(tmp_path):
    """SIGKILL once two replicas are saved; the same command finishes the run, the file
    equals an uninterrupted run's, and the checkpoint folder is gone."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    args = [sys.executable, "-m", "glassgrain.cli", "run", str(KOVACS), "--engine",
            "stochastic", "--replicas", "4", "--subsystems", "20000", "--seed", "9",
            "--set", "protocol[0].duration=2000.0",
            "--set", "run.times={log=[1.0, 2000.0, 9], from_step=1}"]
    ref, out = tmp_path / "ref.nc", tmp_path / "out.nc"
    subprocess.run(args + ["-o", str(ref)], env=env, check=True, capture_output=True)
    folder = pathlib.Path(f"{out}.checkpoint")
    proc = subprocess.Popen(args + ["-o", str(out), "--checkpoint"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if folder.is_dir() and len(list(folder.glob("replica-*.npz"))) >= 2:
            break
        time.sleep(0.02)
    if proc.poll() is not None:
        pytest.fail("the run finished before it could be killed: make it longer")
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not out.exists()
    done = subprocess.run(args + ["-o", str(out), "--checkpoint"], env=env,
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "resuming" in done.stderr
    with xr.open_dataset(ref) as a, xr.open_dataset(out) as b:
        _assert_same(a.load(), b.load())
    assert not folder.exists()
