"""One checkpoint store, for single runs (``run --checkpoint``) and sweeps alike.

A checkpoint is a folder: ``manifest.json`` says whose it is (an identity: the format, the
scene as validated text, what else fixes the run) and which root seed it used; beside it,
one entry file per saved piece (a replica's state, a finished sweep task), each written
atomically. Rules:

- a folder whose manifest names another run is an error naming the folder and what
  differs, never mixed in; a non-empty folder without a manifest is refused too;
- without a seed given, the recorded root seed is adopted, so rerunning the same command
  resumes; a seed given that differs from the recorded one is an error;
- :meth:`CheckpointStore.clear` removes only a folder this store created or resumed.
"""

from __future__ import annotations

import io
import json
import os
import shutil

import numpy as np

from .errors import CheckpointError
from .output import write_atomic, write_netcdf

MANIFEST = "manifest.json"


def manifest(identity, root):
    """The manifest of a checkpoint: the run's identity and its root seed."""
    return {"identity": json.loads(json.dumps(identity)), "seed_entropy": str(root.entropy),
            "seed_spawn_key": [int(k) for k in root.spawn_key]}


class CheckpointStore:
    """A checkpoint folder for one run (see the module docstring).

    Parameters
    ----------
    folder : path
    identity : dict
        JSON-able description of the run; a folder is resumed only when it matches.
    """

    def __init__(self, folder, identity):
        self.folder = os.fspath(folder)
        self.identity = json.loads(json.dumps(identity))
        self.ours = False

    # -- opening ---------------------------------------------------------------------

    def resume(self, requested=None):
        """The run's root SeedSequence, checking the folder.

        ``requested`` is the root the caller would use (None: no seed given). Returns the
        recorded root when the folder holds this run's checkpoint; otherwise
        ``requested`` (or fresh entropy) and the folder is left to :meth:`create`.
        """
        path = os.path.join(self.folder, MANIFEST)
        if os.path.lexists(self.folder) and not os.path.isdir(self.folder):
            raise CheckpointError(self.folder, "", "exists and is not a folder; remove it or "
                                                   "write elsewhere")
        if os.path.exists(path):
            try:
                with open(path) as f:
                    found = json.load(f)
                saved = np.random.SeedSequence(int(found["seed_entropy"]), spawn_key=tuple(
                    int(k) for k in found["seed_spawn_key"]))
                identity = found["identity"]
            except (OSError, ValueError, KeyError, TypeError) as e:
                raise CheckpointError(self.folder, "", f"unreadable checkpoint manifest "
                                                       f"({e}); remove the folder") from None
            keys = sorted(k for k in set(identity) | set(self.identity)
                          if identity.get(k) != self.identity.get(k))
            if requested is not None and (
                    requested.entropy != saved.entropy
                    or tuple(requested.spawn_key) != tuple(saved.spawn_key)):
                keys.append("seed_entropy")
            if keys:
                raise CheckpointError(self.folder, "", f"this checkpoint folder belongs to "
                                                       f"another run (it differs in: "
                                                       f"{', '.join(keys)}); remove it or "
                                                       f"write elsewhere")
            for name in os.listdir(self.folder):      # temporaries of writes cut short
                if name.startswith(".") and name.endswith(".part"):
                    os.remove(os.path.join(self.folder, name))
            self.ours = True
            return saved
        if os.path.isdir(self.folder) and os.listdir(self.folder):
            raise CheckpointError(self.folder, "", f"not a glassgrain checkpoint (no "
                                                   f"{MANIFEST}); remove it or write "
                                                   f"elsewhere")
        parent = os.path.dirname(os.path.abspath(self.folder))
        if not os.path.isdir(parent):
            raise CheckpointError(self.folder, "", f"cannot make the checkpoint folder: "
                                                   f"{parent} does not exist")
        return requested if requested is not None else np.random.SeedSequence()

    def create(self, root):
        """Make the folder and its manifest (once the run is sure to start)."""
        if self.ours:
            return
        os.makedirs(self.folder, exist_ok=True)
        write_atomic(os.path.join(self.folder, MANIFEST),
                     json.dumps(manifest(self.identity, root)).encode(), overwrite=True)
        self.ours = True

    # -- entries ---------------------------------------------------------------------

    def path(self, name):
        return os.path.join(self.folder, name)

    def has(self, name):
        return os.path.exists(self.path(name))

    def save_arrays(self, name, arrays):
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        write_atomic(self.path(name), buf.getvalue(), overwrite=True)

    def load_arrays(self, name):
        if not self.has(name):
            return None
        with np.load(self.path(name)) as f:
            return {k: f[k] for k in f.files}

    def save_dataset(self, name, ds):
        write_netcdf(ds, self.path(name), overwrite=True)

    def clear(self):
        """Remove the folder, if this store made or resumed it."""
        if self.ours:
            shutil.rmtree(self.folder, ignore_errors=True)
            self.ours = False
