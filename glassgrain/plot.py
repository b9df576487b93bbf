"""Figures of glassgrain Datasets: the dispatcher.

This module reads what ``glassgrain run`` writes (an xarray.Dataset or its netCDF file)
and knows no model. A Dataset says which model made it (``attrs["model_kind"]``); that
model's :class:`~glassgrain.registry.ModelSpec` declares its figures
(:class:`~glassgrain.registry.FigureSpec`, imported only when drawn) and, through
``figure_for(ds)``, the default one, read from what the Dataset says (its protocol step
kinds, its variables) and never from its file or scene name. The shared drawing helpers
are :mod:`glassgrain.plotkit`.

Every model also has the ``generic`` figure (:data:`GENERIC`): each data variable whose
last dimension is ``time`` against time, replicas as a band; it is the default of a
model that declares no ``figure_for``.

Figures are built on :class:`matplotlib.figure.Figure` directly (no pyplot, no global
state, no display), so they can be made in threads and in tests. What a user can get
wrong (a file that is not a run's output, Datasets of different models, a figure the
model does not have, a Dataset that lacks what a figure needs) raises
:class:`~glassgrain.errors.PlotError` on one line naming the files.
"""

from __future__ import annotations

import os
import pathlib

from matplotlib.figure import Figure

from . import plotkit, registry
from .errors import PlotError
from .output import check_destination, write_atomic

GENERIC = registry.FigureSpec("generic", "glassgrain.plot:generic",
                              "each variable against time, replicas as a band")


# -- public API ----------------------------------------------------------------------------

def figure(data, kind=None):
    """A figure for one Dataset or several.

    Parameters
    ----------
    data : xarray.Dataset, path, or a list of them
        What ``glassgrain run`` wrote, all of one model kind. Paths are opened (and read
        fully).
    kind : str, optional
        A figure of the model (its spec's ``figures``, or ``generic``); by default the
        one the model's ``figure_for`` reads from the Datasets, which must agree.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    PlotError
        A file that cannot be read or is not a run's output, Datasets of different model
        kinds or (without ``kind``) of different default figures, an unknown kind, more
        Datasets than the figure takes, or a Dataset that lacks what the figure needs.
    """
    items = _as_items(data)
    spec = _model(items)
    chosen = _figure_spec(spec, _default(spec, items) if kind is None else kind)
    if chosen.max_datasets is not None and len(items) > chosen.max_datasets:
        raise PlotError("", "", f"the {chosen.name} figure takes at most "
                                f"{chosen.max_datasets} Dataset(s), got {len(items)}: "
                                f"{_names(items)}")
    return registry.load(chosen.draw)(items)


def default_kind(data):
    """The default figure of these Datasets (one model kind, one default figure).

    Parameters
    ----------
    data : xarray.Dataset, path, or a list of them

    Returns
    -------
    str

    Raises
    ------
    PlotError
        The Datasets are of different model kinds or have different default figures.
    """
    items = _as_items(data)
    return _default(_model(items), items)


def save(fig, path, dpi=120, overwrite=False, inputs=()):
    """Write ``fig`` as a PNG at ``path`` through :func:`glassgrain.output.write_atomic`
    (a reader never sees a half-written image; permissions follow the umask).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : path
    dpi : int
    overwrite : bool
        Replace an existing regular file (else it is refused).
    inputs : paths
        Files the figure was made from, never written over.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    OutputError
        The destination is refused or cannot be written; no partial file is left.
    """
    written = write_atomic(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi),
                           overwrite, inputs)
    return pathlib.Path(written)


def main(paths, output=None, kind=None, overwrite=False):
    """``glassgrain plot OUT.nc [more.nc ...] [-o FIG.png] [--kind K]``.

    Opens the files, builds :func:`figure` and saves it (:func:`save`) to ``output``,
    by default the first file with the suffix ``.png``; an existing output is replaced
    only with ``overwrite``.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    PlotError
        No file, or one that is missing, unreadable or lacks what the figure needs (the
        message names it); nothing is written then.
    OutputError
        The output is refused (it exists, or its folder does not) or cannot be written.
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    paths = [pathlib.Path(p) for p in paths]
    if not paths:
        raise PlotError("", "", "glassgrain plot needs at least one netCDF file")
    out = output if output else paths[0].with_suffix(".png")
    check_destination(out, overwrite, inputs=paths)        # before the work
    return save(figure(paths, kind=kind), out, overwrite=overwrite, inputs=paths)


# -- the generic figure --------------------------------------------------------------------

def generic(items):
    """Each data variable whose last dimension is ``time`` against time, one panel each
    (of the first Dataset's variables), Dataset j in colour Cj, replicas as a band.

    Parameters
    ----------
    items : list of (xarray.Dataset, str)

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    PlotError
        A Dataset without a ``time`` dimension, or with no variable against it.
    """
    for ds, name in items:
        if "time" not in ds.dims:
            dims = ", ".join(map(str, ds.dims)) or "none"
            raise PlotError(name, "", f"the generic figure needs a 'time' dimension; the "
                                      f"Dataset has {dims}")
    ds0, name0 = items[0]
    names = plotkit.series(ds0)
    if not names:
        raise PlotError(name0, "", f"the generic figure needs a variable against time; "
                                   f"the Dataset has "
                                   f"{', '.join(map(str, ds0.data_vars)) or 'none'}")
    fig = Figure(figsize=(8, 2.3 * len(names) + 1.3), layout="constrained")
    axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
    plotkit.series_panels(axes, items, names, xlabel=plotkit.time_label(ds0))
    plotkit.title(fig, ds0, None if len(items) == 1 else
                  f"{len(items)} runs: " + ", ".join(plotkit.run_name(d, n)
                                                     for d, n in items))
    return fig


# -- reading Datasets ----------------------------------------------------------------------

def _as_items(data):
    """[(Dataset, name for messages)] from a Dataset, a path or a list of them."""
    import xarray as xr

    if isinstance(data, (xr.Dataset, str, os.PathLike)):
        data = [data]
    items = [(d, _name(d)) if isinstance(d, xr.Dataset) else _open(d) for d in data]
    if not items:
        raise PlotError("", "", "a figure needs at least one Dataset")
    return items


def _open(path):
    import xarray as xr

    path = pathlib.Path(path)
    if not path.is_file():
        raise PlotError(path, "", "no such file")
    try:
        with xr.open_dataset(path) as ds:
            return ds.load(), str(path)
    except (OSError, ValueError) as e:
        raise PlotError(path, "", f"cannot read as a netCDF Dataset: {e}") from None


def _name(ds):
    """How a Dataset is named in messages: its file, else its scene name."""
    src = ds.encoding.get("source")
    if src:
        return str(src)
    return f"Dataset {ds.attrs.get('scene_name', '(unnamed scene)')!r}"


def _names(items):
    return ", ".join(name for _, name in items)


def _model(items):
    """The spec of the one model kind the Datasets share."""
    by_kind = {}
    for ds, name in items:
        k = ds.attrs.get("model_kind")
        if not k:
            raise PlotError(name, "", "has no 'model_kind' attribute: not the output of "
                                      "glassgrain run")
        by_kind.setdefault(str(k), []).append(name)
    if len(by_kind) > 1:
        which = "; ".join(f"{k}: {', '.join(v)}" for k, v in by_kind.items())
        raise PlotError("", "", f"cannot draw Datasets of different model kinds in one "
                                f"figure ({which})")
    (kind, names), = by_kind.items()
    try:
        return registry.get(kind)
    except KeyError:
        raise PlotError(names[0], "", f"model kind {kind!r} is not registered (known: "
                                      f"{', '.join(registry.kinds())})") from None


def _default(spec, items):
    """The figure the model's ``figure_for`` gives every Dataset (generic without one)."""
    if spec.figure_for is None:
        return GENERIC.name
    defaults = {}
    for ds, name in items:
        defaults.setdefault(spec.figure_for(ds), []).append(name)
    if len(defaults) > 1:
        which = "; ".join(f"{k}: {', '.join(v)}" for k, v in defaults.items())
        raise PlotError("", "", f"the Datasets have different default figures ({which}); "
                                f"choose one with kind= (--kind)")
    return next(iter(defaults))


def _figures(spec):
    """The model's figures, then the generic one unless the model declares its own."""
    own = tuple(spec.figures)
    return own if any(f.name == GENERIC.name for f in own) else (*own, GENERIC)


def _figure_spec(spec, kind):
    for f in _figures(spec):
        if f.name == kind:
            return f
    raise PlotError("", "", f"unknown figure kind {kind!r} for the {spec.kind} model; "
                            f"choose one of {', '.join(f.name for f in _figures(spec))}")
