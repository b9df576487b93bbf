"""Files written by every command are readable by colleagues: created with the
permissions the umask gives (the atomic writer's temporary files start at 0600)."""

from __future__ import annotations

import os
import stat

import pytest

from glassgrain import cli

# The CLI tests' granular hold, on the stochastic engine (the master engine does not
# checkpoint) and with 12 output times.
SCENE = "granular_hold"
OVERRIDES = {"run.engine": "stochastic", "run.times": {"log": [1.0, 100.0, 12]}}


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def _mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


def test_every_command_writes_shareable_files(tmp_path, umask_022, scene_file):
    scene = scene_file(SCENE, overrides=OVERRIDES)
    out, png, fit, sweep = (tmp_path / n for n in ("o.nc", "o.png", "fit.json", "s.nc"))
    assert cli.main(["run", str(scene), "-o", str(out)]) == 0
    assert cli.main(["run", str(scene), "-o", str(out), "--overwrite"]) == 0
    assert cli.main(["plot", str(out), "-o", str(png)]) == 0
    assert cli.main(["fit", str(out), "--law", "knight", "-o", str(fit)]) == 0
    assert cli.main(["sweep", str(scene), "--param", "model.A0=2,3", "-o", str(sweep)]) == 0
    for path in (out, png, fit, sweep):
        assert _mode(path) == 0o644, (path.name, oct(_mode(path)))


def test_checkpoint_files_follow_the_umask(tmp_path, umask_022, monkeypatch, scene_file):
    from glassgrain import checkpoint
    seen = {}
    clear = checkpoint.CheckpointStore.clear

    def spy(self):
        # look at the folder just before the run removes it
        seen.update((n, _mode(os.path.join(self.folder, n))) for n in os.listdir(self.folder))
        clear(self)

    monkeypatch.setattr(checkpoint.CheckpointStore, "clear", spy)
    scene = scene_file(SCENE, overrides=OVERRIDES)
    assert cli.main(["run", str(scene), "-o", str(tmp_path / "o.nc"), "--checkpoint"]) == 0
    assert "manifest.json" in seen and any(n.endswith(".npz") for n in seen)
    assert all(m == 0o644 for m in seen.values()), {n: oct(m) for n, m in seen.items()}
