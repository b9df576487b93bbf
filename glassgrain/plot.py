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

A sweep's output (``glassgrain sweep``: leading dimensions named in
``attrs["sweep_dims"]``, see :mod:`glassgrain.ensemble`) gets the ``sweep`` figure
(:data:`SWEEP`, :func:`sweep`) by default: each variable along one axis as a family of
curves, one per swept point, and each variable along two axes in one panel per swept
point. Any other figure asked for by name draws the sweep's points as the runs they
were (:func:`sweep_points`), as it draws several runs.

Figures are built on :class:`matplotlib.figure.Figure` directly (no pyplot, no global
state, no display), so they can be made in threads and in tests. What a user can get
wrong (a file that is not a run's output, Datasets of different models, a figure the
model does not have, a Dataset that lacks what a figure needs) raises
:class:`~glassgrain.errors.PlotError` on one line naming the files.
"""

from __future__ import annotations

import os
import pathlib

import numpy as np
from matplotlib.figure import Figure

from . import plotkit, registry
from .errors import PlotError
from .output import check_destination, write_atomic

GENERIC = registry.FigureSpec("generic", "glassgrain.plot:generic",
                              "each variable against time, replicas as a band")
SWEEP = registry.FigureSpec("sweep", "glassgrain.plot:sweep",
                            "a sweep: one curve, or one panel, per swept point",
                            max_datasets=1)
# A numeric swept key with more values than this gets a colour bar instead of a legend.
FEW_SWEPT = 5
# Variables along two axes get one panel per swept point up to this many points.
MAX_PANELS = 6
# Curves drawn in a panel of a variable along two axes: at this many values of its first.
CURVES = 5


# -- public API ----------------------------------------------------------------------------

def figure(data, kind=None):
    """A figure for one Dataset or several.

    Parameters
    ----------
    data : xarray.Dataset, path, or a list of them
        What ``glassgrain run`` wrote, all of one model kind. Paths are opened (and read
        fully).
    kind : str, optional
        A figure of the model (its spec's ``figures``, ``generic`` or ``sweep``); by
        default ``sweep`` for the output of a sweep, else the one the model's
        ``figure_for`` reads from the Datasets, which must agree. Any figure but
        ``sweep`` draws a sweep's points as the runs they were (:func:`sweep_points`).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    PlotError
        A file that cannot be read or is not a run's output, Datasets of different model
        kinds or (without ``kind``) of different default figures, a sweep figure of a
        single run, an unknown kind, more Datasets (or swept points) than the figure
        takes, or a Dataset that lacks what the figure needs.
    """
    items = _as_items(data)
    spec = _model(items)
    chosen = _figure_spec(spec, _default(spec, items) if kind is None else kind)
    if chosen.name == SWEEP.name:
        single_runs = [name for ds, name in items if not plotkit.sweep_dims(ds)]
        if single_runs:
            what = "is a single run" if len(single_runs) == 1 else "are single runs"
            raise PlotError("", "", f"the sweep figure draws the output of glassgrain "
                                    f"sweep; {', '.join(single_runs)} {what} (choose "
                                    f"another figure with kind= (--kind) to draw each "
                                    f"swept point as a run)")
    else:
        items = [point for ds, name in items for point in sweep_points(ds, name)]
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
    plotkit.title(fig, ds0, None if len(items) == 1 else plotkit.runs_line(items))
    return fig


# -- sweeps --------------------------------------------------------------------------------

def sweep_points(ds, name):
    """The runs of a sweep, one (Dataset, name) per swept point in task order; a single
    run is returned as it is.

    Each point is what its task wrote: the sweep dimensions selected (their coordinates
    stay, as scalars, so :func:`glassgrain.plotkit.run_name` can tell the points apart),
    the per-task variables ``task_<attribute>`` back as the attributes they were (the
    task's own ``scene``, where a model figure reads protocol values) and the sweep's
    own attributes dropped.
    """
    dims = plotkit.sweep_dims(ds)
    if not dims:
        return [(ds, name)]
    _check_sweep(ds, name)
    points = []
    for index in np.ndindex(*(ds.sizes[d] for d in dims)):
        point = ds.isel(dict(zip(dims, index)))
        tasks = [str(v) for v in point.data_vars if str(v).startswith("task_")]
        attrs = {k: v for k, v in point.attrs.items() if not k.startswith("sweep_")}
        # task_index is the sweep's own record (the task's seed child), not an attribute
        attrs.update({v.removeprefix("task_"): point[v].values[()] for v in tasks
                      if v != "task_index"})
        point = point.drop_vars(tasks)
        point.attrs = attrs
        points.append((point, f"{name} [{plotkit.swept_values(point)}]"))
    return points


def _check_sweep(ds, name):
    missing = [d for d in plotkit.sweep_dims(ds) if d not in ds.dims]
    if missing:
        raise PlotError(name, "", f"attribute sweep_dims names {', '.join(missing)}, "
                                  f"which the Dataset does not have as dimensions")


def _along(da, ds):
    """The axes a variable of one run is drawn along: its dimensions other than
    ``replica``, each with an index coordinate; None when one has none (a protocol step,
    a bounds vertex)."""
    dims = [d for d in da.dims if d != "replica"]
    return dims if all(d in ds.indexes for d in dims) else None


def _axis_label(ds, dim):
    return plotkit.time_label(ds) if dim == "time" else plotkit.label(ds[dim], 40)


def _colours(ds, dims, n):
    """(colour and line style of each point, colour bar or None).

    One numeric swept key: viridis, cut at 0.9 (its yellow end is too light on white);
    with more than :data:`FEW_SWEPT` values the colour is the value's place on a linear
    (or, for positive values spanning two decades, log) scale with a colour bar; with
    fewer it is the value's rank, so that close values stay apart in the legend. Else
    the cycle C0..C9, with a line style per round of ten.
    """
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import LinearSegmentedColormap, LogNorm, Normalize

    values = ds[dims[0]].values
    if len(dims) > 1 or values.dtype.kind not in "iuf":
        return [(f"C{j % 10}", ("-", "--", ":", "-.")[j // 10 % 4]) for j in range(n)], None
    cmap = plotkit.cmap("viridis")
    if n <= FEW_SWEPT:
        rank = np.argsort(np.argsort(values))
        return [(cmap(0.9 * r / max(n - 1, 1)), "-") for r in rank], None
    v = values.astype(float)
    log = np.all(v > 0) and v.max() / v.min() >= 100
    norm = (LogNorm if log else Normalize)(v.min(), v.max())
    cut = LinearSegmentedColormap.from_list("viridis_cut", cmap(np.linspace(0, 0.9, 256)))
    return [(cut(norm(x)), "-") for x in v], ScalarMappable(norm, cut)


def sweep(items):
    """A sweep's figure: a family of curves, one per swept point.

    Each variable along one axis (``time``, or another indexed dimension) is one panel,
    a curve per swept point, its replicas as a band (mean +- std across replicas);
    variables along the same axis share it. The points are told apart by a colour map
    with a colour bar for one numeric swept key of more than :data:`FEW_SWEPT` values,
    by a legend otherwise. A variable along two axes (a distribution along time, a
    response along depth) is drawn in one panel per swept point, curves along its
    second axis at a few values of its first, averaged over replicas, when the sweep has
    at most :data:`MAX_PANELS` points; the subtitle names what is not drawn.

    Parameters
    ----------
    items : list of one (xarray.Dataset, str)
        The output of ``glassgrain sweep``.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    PlotError
        Not one sweep Dataset, or one with no variable along an indexed axis.
    """
    ds, name = plotkit.single(items, SWEEP.name)
    dims = plotkit.sweep_dims(ds)
    if not dims:
        raise PlotError(name, "", "the sweep figure needs the output of glassgrain sweep "
                                  "(attribute 'sweep_dims')")
    points = sweep_points(ds, name)
    ds0 = points[0][0]
    # by the number of indexed axes a variable of one run has (none: not drawn)
    curves, panels, skipped = {}, [], []
    for var, da in ds0.data_vars.items():
        along = _along(da, ds0) or ()
        if len(along) == 1:
            curves.setdefault(along[0], []).append(str(var))
        elif len(along) == 2 and len(points) <= MAX_PANELS:
            panels.append(str(var))
        elif along:
            skipped.append(str(var))
    if not curves and not panels:
        raise PlotError(name, "", f"the sweep figure needs a variable along an indexed "
                                  f"axis; the Dataset has "
                                  f"{', '.join(map(str, ds0.data_vars)) or 'none'}")
    # the time axis first, the others in the Dataset's order
    order = sorted(curves, key=lambda d: d != "time")
    family = [(d, v) for d in order for v in curves[d]]
    n_cols = len(points) if panels else 1
    fig = Figure(figsize=(max(8.0, 3.3 * n_cols), 2.4 * len(family) + 3.0 * len(panels)
                          + 1.4), layout="constrained")
    grid = fig.add_gridspec(len(family) + len(panels), n_cols)
    colours, bar = _colours(ds, dims, len(points))
    axes, first_of = [], {}
    for row, (dim, var) in enumerate(family):
        ax = fig.add_subplot(grid[row, :], sharex=first_of.get(dim))
        first_of.setdefault(dim, ax)
        axes.append(ax)
        for (point, _), (colour, ls) in zip(points, colours):
            plotkit.band(ax, point[dim].values, plotkit.per_replica(point[var]), colour,
                         label=plotkit.swept_values(point), ls=ls)
        _scale_x(ax, ds0, dim)
        plotkit.maybe_log_y(ax, ds[var].values)
        ax.set_ylabel(plotkit.label(ds0[var]))
        ax.set_xlabel(_axis_label(ds0, dim))
        ax.grid(alpha=0.3)
    for row, var in enumerate(panels, start=len(family)):
        share = None
        for col, (point, _) in enumerate(points):
            ax = fig.add_subplot(grid[row, col], sharex=share, sharey=share)
            share = share or ax
            _panel(ax, point, var)
            ax.set_title(plotkit.swept_values(point), fontsize=9)
    if axes and bar is not None:
        fig.colorbar(bar, ax=axes, label=plotkit.label(ds[dims[0]], 30))
    elif axes:
        axes[0].legend(fontsize=8, ncol=1 + len(points) // 8)
    sub = plotkit.engine_line(ds0)
    if skipped:
        sub += (f"\nnot drawn: {', '.join(sorted(skipped))} (variables along two axes get "
                f"a panel per swept point up to {MAX_PANELS} points, along more none; "
                f"choose a figure of the model with kind= (--kind))")
    plotkit.title(fig, ds, sub)
    return fig


def _scale_x(ax, ds, dim):
    """A log x axis for ``time`` (:func:`glassgrain.plotkit.set_time_scale`) and for an
    axis of positive values spanning two decades that are spaced evenly in log rather
    than linearly (a linear axis of bins starting near 0 stays linear)."""
    x = np.asarray(ds[dim].values, dtype=float)
    if dim == "time":
        plotkit.set_time_scale(ax, x)
        return
    lo, hi = plotkit.positive_span(x)
    if lo is None or not np.all(x > 0) or hi / lo <= 100 or x.size < 3:
        return
    step, log_step = np.diff(x), np.diff(np.log(x))
    if np.std(log_step) / abs(np.mean(log_step)) < np.std(step) / abs(np.mean(step)):
        ax.set_xscale("log")


def _panel(ax, ds, var):
    """A variable along two axes, for one run: one curve at each value of an axis with
    at most :data:`CURVES` values (moment orders, a few depths), along the other; else
    curves along the second axis at :data:`CURVES` values of the first (evenly spaced in
    log when they span decades). Averaged over replicas; a log y axis, empty bins
    masked, when the values are >= 0 and the positive ones span decades."""
    da = ds[var]
    first, second = _along(da, ds)
    if ds.sizes[second] <= CURVES < ds.sizes[first]:
        first, second = second, first
    with plotkit.quiet():
        values = np.nanmean(plotkit.per_replica(da.transpose(..., first, second)), axis=0)
    at = ds[first].values
    keep = np.flatnonzero(np.isfinite(values).any(axis=1))
    if keep.size == 0:
        return
    lo, hi = plotkit.positive_span(at[keep])
    if lo is not None and np.all(at[keep] > 0) and hi / lo > 100:
        wanted = np.geomspace(lo, hi, CURVES)
        picks = np.unique([keep[np.argmin(np.abs(np.log(at[keep] / w)))] for w in wanted])
    else:
        picks = keep[np.unique(np.round(np.linspace(0, keep.size - 1, CURVES)).astype(int))]
    lo, hi = plotkit.positive_span(values[picks])
    log = lo is not None and np.all(values[picks][np.isfinite(values[picks])] >= 0) \
        and hi / lo > 100
    cmap = plotkit.cmap("plasma")
    for n, i in enumerate(picks):
        y = plotkit.log_safe(values[i]) if log else values[i]
        ax.plot(ds[second].values, y, color=cmap(0.85 * n / max(len(picks) - 1, 1)),
                label=f"{first} = {at[i]:.3g}" if at.dtype.kind in "iuf" else
                f"{first} = {at[i]}")
    if log:
        ax.set_yscale("log")
    _scale_x(ax, ds, second)
    ax.set_xlabel(_axis_label(ds, second))
    ax.set_ylabel(plotkit.label(da, 30) + ("\nreplica mean" if "replica" in da.dims
                                           else ""))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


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
    """The sweep figure for a sweep, else the figure the model's ``figure_for`` gives
    every Dataset (generic without one)."""
    if any(plotkit.sweep_dims(ds) for ds, _ in items):
        return SWEEP.name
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
    """The model's figures, then the generic and sweep ones unless the model declares
    its own of those names."""
    own = tuple(spec.figures)
    names = {f.name for f in own}
    return own + tuple(f for f in (GENERIC, SWEEP) if f.name not in names)


def _figure_spec(spec, kind):
    for f in _figures(spec):
        if f.name == kind:
            return f
    raise PlotError("", "", f"unknown figure kind {kind!r} for the {spec.kind} model; "
                            f"choose one of {', '.join(f.name for f in _figures(spec))}")
