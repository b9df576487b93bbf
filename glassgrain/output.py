"""Datasets, provenance and the one atomic writer.

Every engine of every model returns a :class:`Result` (variables, coordinates and the
model's own attributes); :func:`dataset` adds the run's provenance (:func:`provenance`:
the scene as validated TOML text, the seed, the engine and why, package versions) and CF
attributes, and builds the xarray.Dataset. netCDF attributes hold only strings and numbers.

:func:`write_atomic` is the only way glassgrain writes a file (netCDF, PNG, JSON,
checkpoints): a temporary file in the destination's folder, renamed into place once
complete, so a failure never leaves a partial file; created with the permissions the
user's umask gives (``mkstemp`` alone makes 0600 files colleagues cannot read); an
existing file is replaced only when asked, and something that is not a regular file never.
"""

from __future__ import annotations

import datetime
import os
import sys
import tempfile
from dataclasses import dataclass, field
from importlib import metadata

import numpy as np

from .errors import OutputError, OutputExistsError

CONVENTIONS = "CF-1.10"


@dataclass(frozen=True)
class Result:
    """What an engine returns: ``variables`` and ``coords`` map name -> (dims, values,
    attrs); ``attrs`` are the model's own global attributes (parameters, scheme, what a
    figure needs)."""

    variables: dict
    coords: dict = field(default_factory=dict)
    attrs: dict = field(default_factory=dict)


def versions():
    """Versions of the packages that shaped a result, as one string."""
    names = ("glassgrain", "numpy", "numba", "scipy", "xarray", "netCDF4")
    parts = [f"python={sys.version.split()[0]}"]
    for n in names:
        try:
            parts.append(f"{n}={metadata.version(n)}")
        except metadata.PackageNotFoundError:
            parts.append(f"{n}=unknown")
    return " ".join(parts)


def clean_attr(v):
    """netCDF attributes take strings and numbers only: no bools, None or dicts."""
    if isinstance(v, bool):
        return int(v)
    if v is None:
        return ""
    if isinstance(v, (int, float, str, np.integer, np.floating)):
        return v
    if isinstance(v, (list, tuple, np.ndarray)):
        arr = np.asarray(v)
        return arr if arr.dtype.kind in "if" else " ".join(str(x) for x in v)
    return str(v)


def provenance(scene, engine, reason, root, random):
    """The global attributes every run carries (one function for every model)."""
    return {
        "title": scene.title,
        "source": f"glassgrain {engine} engine, {scene.kind} model",
        "scene_name": scene.name,
        "scene": scene.to_toml(),
        "model_kind": scene.kind,
        "engine": engine,
        "engine_choice": reason,
        "seed_entropy": str(root.entropy) if random else "none (deterministic)",
        "seed_spawn_key": " ".join(str(k) for k in root.spawn_key),
        "versions": versions(),
    }


def make_dataset(*, variables, coords, attrs):
    """Build a Dataset; ``variables``/``coords`` map name -> (dims, values, attrs)."""
    import xarray as xr

    data = {k: xr.Variable(d, np.asarray(v), a) for k, (d, v, a) in variables.items()}
    crds = {k: xr.Variable(d, np.asarray(v), a) for k, (d, v, a) in coords.items()}
    ds = xr.Dataset(data, coords=crds)
    ds.attrs.update({k: clean_attr(v) for k, v in attrs.items()})
    ds.attrs.setdefault("Conventions", CONVENTIONS)
    ds.attrs.setdefault("history", f"{timestamp()} created by glassgrain")
    return ds


def dataset(result, provenance_attrs):
    """The Dataset of an engine's Result: the model's attributes, then the provenance
    (which the model cannot overwrite)."""
    return make_dataset(variables=result.variables, coords=result.coords,
                        attrs={**result.attrs, **provenance_attrs})


def timestamp():
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


# -- writing -----------------------------------------------------------------------------

def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def check_destination(path, overwrite=False):
    """Refuse, before any work, a destination that cannot or must not be written: an
    existing file without ``overwrite``, something that is not a regular file, a folder
    that does not exist. Returns the path as a string."""
    path = os.fspath(path)
    if not path or path.endswith(os.sep):
        raise OutputError(path, "", "is not a file name")
    if os.path.lexists(path):
        if not os.path.isfile(path):
            raise OutputError(path, "", "exists and is not a regular file; choose another "
                                        "output")
        if not overwrite:
            raise OutputExistsError(path)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise OutputError(path, "", f"cannot write: the folder {folder} does not exist")
    return path


def write_atomic(path, write, overwrite=False):
    """Write a file atomically.

    Parameters
    ----------
    path : path
    write : bytes, or callable(temporary path)
        The content, or a function that writes it to the path it is given.
    overwrite : bool
        Replace an existing regular file.

    Raises
    ------
    OutputError
        The destination is refused (see :func:`check_destination`) or the write failed
        (a full or read-only disk): one line naming the path; no partial file is left.
    """
    path = check_destination(path, overwrite)
    folder = os.path.dirname(os.path.abspath(path))
    base = os.path.basename(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{base}.", suffix=".part", dir=folder)
    except OSError as e:
        raise OutputError(path, "", f"cannot write: {e.strerror or e}") from None
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        if callable(write):
            os.close(fd)
            write(tmp)
        else:
            with os.fdopen(fd, "wb") as f:
                f.write(write)
        os.replace(tmp, path)
    except OSError as e:
        _remove(tmp)
        raise OutputError(path, "", f"cannot write: {e.strerror or e}") from None
    except BaseException:
        _remove(tmp)
        raise
    return path


def _remove(tmp):
    try:
        os.remove(tmp)
    except FileNotFoundError:
        pass


def write_netcdf(ds, path, overwrite=False):
    """Write ``ds`` to ``path`` atomically (see :func:`write_atomic`)."""
    return write_atomic(path, lambda tmp: ds.to_netcdf(tmp, engine="netcdf4"), overwrite)
