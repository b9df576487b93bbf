"""Dataset assembly (CF attributes, provenance) and the atomic netCDF write.

Every engine's result becomes one xarray.Dataset of the same shape: dims ``replica``
(stochastic engine only) and ``time``; the drive and the active protocol step as
coordinates along time; ``step_start``; one variable per requested observable with
``long_name`` and ``units``. netCDF attributes hold only strings and numbers.
"""

from __future__ import annotations

import datetime
import os
import sys
import tempfile
from importlib import metadata

import numpy as np
import xarray as xr

CONVENTIONS = "CF-1.10"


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


def _clean_attr(v):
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


def make_dataset(*, variables, coords, attrs):
    """Build a Dataset; ``variables``/``coords`` map name -> (dims, values, attrs)."""
    data = {k: xr.Variable(d, np.asarray(v), a) for k, (d, v, a) in variables.items()}
    crds = {k: xr.Variable(d, np.asarray(v), a) for k, (d, v, a) in coords.items()}
    ds = xr.Dataset(data, coords=crds)
    ds.attrs.update({k: _clean_attr(v) for k, v in attrs.items()})
    ds.attrs.setdefault("Conventions", CONVENTIONS)
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    ds.attrs.setdefault("history", f"{stamp} created by glassgrain")
    return ds


class OutputExistsError(FileExistsError):
    pass


def write_netcdf(ds, path, overwrite=False):
    """Write ``ds`` to ``path`` atomically: a temporary file in the same folder, renamed
    into place once complete, so a failure never leaves a partial file. An existing file
    is kept unless ``overwrite``."""
    path = os.fspath(path)
    if os.path.exists(path) and not overwrite:
        raise OutputExistsError(f"{path} exists; pass overwrite (--overwrite) to replace it")
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".glassgrain-", suffix=".nc.part", dir=folder)
    os.close(fd)
    try:
        ds.to_netcdf(tmp, engine="netcdf4")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path
