"""Matplotlib figures from glassgrain Datasets.

This module reads what ``glassgrain run`` writes (an xarray.Dataset or its netCDF file)
and nothing else: the observables, the ``time``/``drive``/``step`` coordinates, the
``step_start`` variable and the global attributes, among them the scene as TOML text
(``attrs["scene"]``), which says which experiment the run is. It never touches an
engine. Figures are built on :class:`matplotlib.figure.Figure` directly (no pyplot, no
global state, no display), so they can be made in threads and in tests.

Kinds of figure (``figure(..., kind=...)``; detected from the scene when not given):

``generic`` / ``compaction``
    Each observable against time (log axis when the times span decades), replicas as a
    band (mean +- standard deviation across replicas, thin lines when there are few),
    the drive as a step plot in its own panel below, dotted lines at the step starts;
    with a ``histogram``, an extra panel with the distribution at a few output times.
    Slow compaction (notes, "Granular dynamics and the trap model") is density against
    log t under a constant tapping amplitude.
``kovacs``
    The Kovacs memory effect (notes, "Slow compaction"): after the switch to T2 at
    t_sw the energy leaves its equilibrium value E_eq(T2) = T2 Tg / (T2 - Tg) and comes
    back; the figure shows E(t) - E_eq(T2) against t - t_sw (log axis), per replica band,
    next to the curve as written (the whole history, or from the switch on when the
    scene's output times count from it) and the drive. Without an equilibrium (the
    granular family) the reference is the switching value ``reaches``.
``josserand``
    Josserand's memory experiment: several preparations (tap at Gamma_a until the density
    reaches rho_0, then at Gamma_b) compared after the jump, density against t - t_sw
    (log axis); the preparation with Gamma_a = Gamma_b (the moderate one) is the dashed
    reference, and a second panel shows each curve's difference from it.
``nowak``
    Nowak's annealing cycle: density against Gamma, arrows along the direction of
    travel, rising branches and falling branches in two colours.
``aging``
    Two-time correlation Pi(t_w + lag, t_w) against lag (log axis) for each t_w, and
    against lag / t_w, where the curves of an aging system collapse (notes, trap model
    below Tg: the only time scale is the age of the system).
"""

from __future__ import annotations

import os
import pathlib
import tempfile
import textwrap
import tomllib

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import FancyArrowPatch

KINDS = ("compaction", "kovacs", "josserand", "nowak", "aging", "statics", "generic")

# Variables that are not observables against time.
_NOT_OBSERVABLES = {"step_start", "switch_bracket", "histogram", "correlation"}
# Thin per-replica lines are drawn under the band when there are at most this many.
_FEW_REPLICAS = 8
_UP, _DOWN, _FLAT = "#c0392b", "#1f5fa8", "0.5"
_DRIVE_LABEL = {"T": "temperature T", "Gamma": r"tap intensity $\Gamma$"}


# -- public API ------------------------------------------------------------------------

def figure(data, kind=None):
    """A figure for one Dataset or several.

    Parameters
    ----------
    data : xarray.Dataset, path, or a list of them
        What ``glassgrain run`` wrote. Paths are opened (and read fully).
    kind : str, optional
        One of :data:`KINDS`; by default detected from the scene (the protocol step kinds
        in ``attrs["scene"]``, the scene name) and the variables.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        An unknown kind, or a Dataset that lacks what the kind needs (the message names
        the Dataset's file or scene and the missing variable or attribute).
    """
    items = _as_items(data)
    if kind is None:
        kind = detect_kind([ds for ds, _ in items])
    if kind not in KINDS:
        raise ValueError(f"unknown figure kind {kind!r}; choose one of {', '.join(KINDS)}")
    if kind in ("nowak", "aging") and len(items) > 1:
        raise ValueError(f"the {kind} figure takes one Dataset, got {len(items)}: "
                         f"{', '.join(name for _, name in items)}")
    return _BUILDERS[kind](items)


def detect_kind(datasets):
    """The default figure kind for these Datasets (see the module docstring)."""
    kinds = [_kind_of(ds) for ds in datasets]
    if len(set(kinds)) == 1:
        return kinds[0]
    return "generic"


def save(fig, path, dpi=120):
    """Write ``fig`` as a PNG at ``path`` atomically (a temporary file, then a rename),
    so a reader never sees a half-written image. Returns the path."""
    path = pathlib.Path(path)
    folder = path.parent if str(path.parent) else pathlib.Path(".")
    if not folder.is_dir():
        raise ValueError(f"cannot write {path}: the folder {folder} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            fig.savefig(f, format="png", dpi=dpi)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def main(paths, output=None, kind=None):
    """``glassgrain plot OUT.nc [more.nc ...] [-o FIG.png] [--kind K]``.

    Opens the files, builds :func:`figure` and saves it to ``output`` (default: the
    first file with the suffix ``.png``). Returns the path written. A missing or
    unreadable file, or one that lacks what the kind needs, is a ValueError that names it.
    """
    import xarray as xr

    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    paths = [pathlib.Path(p) for p in paths]
    if not paths:
        raise ValueError("glassgrain plot needs at least one netCDF file")
    items = []
    for p in paths:
        if not p.is_file():
            raise ValueError(f"{p}: no such file")
        try:
            with xr.open_dataset(p) as ds:
                items.append((ds.load(), str(p)))
        except (OSError, ValueError) as e:
            raise ValueError(f"{p}: cannot read as a netCDF Dataset: {e}") from None
    out = pathlib.Path(output) if output else paths[0].with_suffix(".png")
    fig = figure([ds for ds, _ in items] if len(items) > 1 else items[0][0], kind=kind)
    return save(fig, out)


# -- reading Datasets ------------------------------------------------------------------

def _as_items(data):
    """[(Dataset, name for messages)] from a Dataset, a path or a list of them."""
    import xarray as xr

    if isinstance(data, (xr.Dataset, str, os.PathLike)):
        data = [data]
    items = []
    for d in data:
        if isinstance(d, xr.Dataset):
            items.append((d, _name(d)))
        else:
            with xr.open_dataset(d) as ds:
                items.append((ds.load(), str(d)))
    if not items:
        raise ValueError("figure() needs at least one Dataset")
    return items


def _name(ds):
    """How a Dataset is named in messages: its file, else its scene name."""
    src = ds.encoding.get("source")
    if src:
        return str(src)
    return f"Dataset {ds.attrs.get('scene_name', '(unnamed scene)')!r}"


def _scene(ds):
    """The scene table (parsed ``attrs["scene"]``), {} when absent or unreadable."""
    text = ds.attrs.get("scene")
    if not isinstance(text, str):
        return {}
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return {}


def _protocol(ds):
    return [p for p in _scene(ds).get("protocol", []) if isinstance(p, dict)]


def _kind_of(ds):
    if ds.attrs.get("engine") == "statics":
        return "statics"
    kinds = {p.get("kind") for p in _protocol(ds)}
    name = str(ds.attrs.get("scene_name", "")).lower()
    if "kovacs" in kinds or "kovacs" in name:
        return "kovacs"
    if "amplitude_jump" in kinds or "josserand" in name:
        return "josserand"
    if "nowak_cycle" in kinds or "nowak" in name:
        return "nowak"
    if "correlation" in ds.data_vars or "aging" in name:
        return "aging"
    if ds.attrs.get("family") == "granular" or "compaction" in name:
        return "compaction"
    return "generic"


def _require(ds, name, kind, variables=(), attrs=(), steps=None):
    missing = [v for v in variables if v not in ds.variables]
    missing += [f"attribute {a!r}" for a in attrs if a not in ds.attrs]
    if missing:
        have = ", ".join(sorted(map(str, ds.data_vars))) or "none"
        raise ValueError(f"{name}: the {kind} figure needs {', '.join(map(repr, missing))}"
                         f", which the Dataset lacks (its variables: {have})")
    if steps is not None and ds.sizes.get("step", 0) < steps:
        raise ValueError(f"{name}: the {kind} figure needs a protocol with at least "
                         f"{steps} steps (a switch); 'step_start' has "
                         f"{ds.sizes.get('step', 0)}")


def _per_replica(da):
    """Values as a (replica, ...) array; a master-engine variable is one 'replica'."""
    v = np.asarray(da.values, dtype=float)
    return v if "replica" in da.dims else v[np.newaxis]


def _origin(ds):
    """Index of the protocol step the ``time`` coordinate counts from (0: the start)."""
    try:
        return int(ds["time"].attrs.get("origin_step", 0))
    except (TypeError, ValueError):
        return 0


def _absolute_time(ds):
    """(replica, time) output times since the protocol start: ``time_absolute`` when the
    Dataset has it, else ``time`` plus the start of its origin step."""
    n_rep = ds.sizes.get("replica", 1)
    if "time_absolute" in ds.variables:
        return np.broadcast_to(_per_replica(ds["time_absolute"]),
                               (n_rep, ds.sizes["time"])).copy()
    t = np.broadcast_to(ds["time"].values.astype(float), (n_rep, ds.sizes["time"])).copy()
    k = _origin(ds)
    if k and "step_start" in ds.variables:
        t += _per_replica(ds["step_start"])[:, k][:, np.newaxis]
    return t


def _observables(ds):
    """Names of the observables against time, family means first."""
    names = [str(n) for n, v in ds.data_vars.items()
             if n not in _NOT_OBSERVABLES and v.dims and v.dims[-1] == "time"]
    first = ("energy", "density", "free_volume")
    return sorted(names, key=lambda n: (first.index(n) if n in first else len(first)))


def _engine_line(ds):
    eng = ds.attrs.get("engine", "?")
    if eng == "stochastic":
        return (f"stochastic engine, {ds.sizes.get('replica', '?')} replicas x "
                f"{ds.attrs.get('subsystems', '?')} subsystems; lines: replica mean, "
                f"bands: mean $\\pm$ std across replicas")
    return f"{eng} engine"


def _drive_name(ds):
    return str(ds.attrs.get("drive_name", "drive"))


def _sym(ds):
    return r"$\Gamma$" if _drive_name(ds) == "Gamma" else _drive_name(ds)


# -- labels ----------------------------------------------------------------------------

def _units(da):
    u = str(da.attrs.get("units", "")).strip()
    return "dimensionless" if u in ("1", "") else u


def _label(da, width=34):
    long = str(da.attrs.get("long_name", da.name))
    return textwrap.fill(f"{long} ({_units(da)})", width)


def _time_label(ds, what=None):
    """Axis label of a time axis; by default the ``time`` coordinate's own meaning."""
    noun = "taps" if ds.attrs.get("family") == "granular" else "time"
    if what is None:
        k = _origin(ds)
        what = "t" if k == 0 else f"$t - t_{{{k}}}$ since step {k} starts"
    return f"{noun} {what} (units of the hop time $\\tau_0$)"


def _drive_label(ds):
    d = _drive_name(ds)
    return f"{_DRIVE_LABEL.get(d, d)} (dimensionless)"


def _title(fig, ds, extra=None):
    title = ds.attrs.get("title", ds.attrs.get("scene_name", ""))
    sub = _engine_line(ds) if extra is None else extra
    fig.suptitle(f"{textwrap.fill(str(title), 90)}\n{sub}", fontsize=11)


# -- drawing helpers -------------------------------------------------------------------

def _positive_span(x):
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x) & (x > 0)]
    return (x.min(), x.max()) if x.size else (None, None)


def _set_time_scale(ax, t):
    lo, hi = _positive_span(t)
    if lo is not None and hi / lo > 100 and np.nanmin(t) > 0:
        ax.set_xscale("log")


def _band(ax, x, y, color, label=None, lw=1.8, ls="-", thin=True):
    """Mean +- std across replicas of y (replica, n) against x (n,) or (replica, n)."""
    y = np.atleast_2d(y)
    x = np.broadcast_to(x, y.shape)
    if y.shape[0] == 1:
        return ax.plot(x[0], y[0], color=color, lw=lw, ls=ls, label=label)[0]
    if thin and y.shape[0] <= _FEW_REPLICAS:
        for r in range(y.shape[0]):
            ax.plot(x[r], y[r], color=color, lw=0.5, alpha=0.45)
    with np.errstate(invalid="ignore"), _quiet():
        mean, std = np.nanmean(y, axis=0), np.nanstd(y, axis=0)
        # replicas' own clocks (absolute times after their own switches) differ a little:
        # the band is drawn at their mean time
        xm = x[0] if np.array_equal(x, np.broadcast_to(x[0], x.shape)) else np.nanmean(x, 0)
    ax.fill_between(xm, mean - std, mean + std, color=color, alpha=0.25, lw=0)
    return ax.plot(xm, mean, color=color, lw=lw, ls=ls, label=label)[0]


class _quiet:
    """Silence numpy's 'Mean of empty slice' for all-nan columns (protocol ended)."""

    def __enter__(self):
        import warnings
        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        self._w.__exit__(*exc)


def _step_lines(axes, ds, logx, absolute=False):
    """Dotted vertical lines at the protocol step starts (t = 0 is not drawn on a log
    axis); one line per replica when the replicas switch at their own times. On the
    ``time`` axis (``absolute=False``) they are counted from its origin step."""
    if "step_start" not in ds.variables:
        return
    starts = _per_replica(ds["step_start"])
    if not absolute and _origin(ds):
        starts = starts - starts[:, _origin(ds)][:, np.newaxis]
    drawn = False
    for s in np.unique(np.round(starts[np.isfinite(starts)], 12)):
        if s <= 0 and (logx or s == 0):
            continue
        for ax in axes:
            ax.axvline(s, color="0.35", ls=":", lw=0.9, alpha=0.8,
                       label=None if drawn else "step start")
        drawn = True


def _drive_panel(ax, ds, logx, drive=None, where="post", absolute=False):
    """The drive against time as a step plot. By default the ``drive`` coordinate (in
    force at each output time, held until the next: ``where="post"``); ``where="pre"``
    draws each value over the interval that ends at its output (stair-end outputs). The time
    axis is ``time`` or, with ``absolute``, the time since the protocol start."""
    drive = _per_replica(ds["drive"]) if drive is None else np.atleast_2d(drive)
    t = np.broadcast_to(_absolute_time(ds) if absolute else ds["time"].values,
                        drive.shape)
    for r in range(drive.shape[0]):
        ax.step(t[r], drive[r], where=where, color="k", lw=1.2 if r == 0 else 0.6,
                alpha=1.0 if r == 0 else 0.5)
    ax.set_ylabel(textwrap.fill(_drive_label(ds), 18))
    ax.set_xlabel(_time_label(ds, "t" if absolute else None))
    if logx:
        ax.set_xscale("log")
    lo, hi = np.nanmin(drive), np.nanmax(drive)
    pad = 0.1 * (hi - lo) if hi > lo else 0.1 * abs(hi) + 0.1
    ax.set_ylim(lo - pad, hi + pad)
    ax.grid(alpha=0.3)


def _maybe_log_y(ax, y):
    lo, hi = _positive_span(y)
    y = np.asarray(y, dtype=float)
    if lo is not None and np.all(y[np.isfinite(y)] > 0) and hi / lo > 100:
        ax.set_yscale("log")


def _after_switch(ds, obs, n_grid=150):
    """(x, y): ``obs`` after each replica's switch (the start of the last protocol step)
    on a common axis x = t - t_sw, y of shape (replica, len(x)).

    When ``time`` counts from the switch (``times.from_step``) it is that axis already.
    Otherwise t - t_sw is rebuilt from the absolute times and the recorded switch times:
    only finite values strictly after the switch are kept (outputs after the protocol's
    end are nan); one replica keeps its own points, several are interpolated in
    log(t - t_sw) onto a grid over the range every replica covers, so that mean and
    spread are taken at equal t - t_sw.
    """
    y = _per_replica(ds[obs])
    last = ds.sizes["step"] - 1
    if _origin(ds) == last:
        x = ds["time"].values.astype(float)
        keep = (x > 0) & np.isfinite(y).any(axis=0)
        return (x[keep], y[:, keep]) if keep.any() else (None, None)
    t = _absolute_time(ds)
    ts = _per_replica(ds["step_start"])[:, last]
    parts = []
    for r, s in enumerate(ts):
        keep = (t[r] > s) & np.isfinite(y[r])
        if keep.sum() >= 1:
            parts.append((t[r][keep] - s, y[r][keep]))
    if not parts:
        return None, None
    if len(parts) == 1 and len(ts) == 1:
        return parts[0][0], parts[0][1][np.newaxis]
    lo = max(p[0].min() for p in parts)
    hi = min(p[0].max() for p in parts)
    x = np.geomspace(lo, hi, n_grid) if hi > lo else np.array([lo])
    return x, np.vstack([np.interp(np.log(x), np.log(dx), v) for dx, v in parts])


def _interp_inside(x, xp, fp):
    """np.interp in log x, nan outside [xp[0], xp[-1]] (never a clamped extrapolation)."""
    out = np.interp(np.log(x), np.log(xp), fp)
    out[(x < xp[0]) | (x > xp[-1])] = np.nan
    return out


# -- generic / compaction --------------------------------------------------------------

def _generic(items, kind="generic"):
    ds0, name0 = items[0]
    names = _observables(ds0)
    for ds, name in items:
        _require(ds, name, kind, variables=["time", "drive"])
    if not names:
        raise ValueError(f"{name0}: the {kind} figure needs an observable against time "
                         f"(e.g. 'energy', 'density', 'activity'); the Dataset has "
                         f"{', '.join(map(str, ds0.data_vars)) or 'none'}")
    hist = [(ds, n) for ds, n in items if "histogram" in ds.data_vars]
    n_rows = len(names) + 1
    fig = Figure(figsize=(10.5 if hist else 8, 2.3 * n_rows + 1.3), layout="constrained")
    grid = fig.add_gridspec(n_rows, 2 if hist else 1,
                            height_ratios=[1.0] * len(names) + [0.6],
                            width_ratios=[1.6, 1.0] if hist else None)
    axes = [fig.add_subplot(grid[0, 0])]
    axes += [fig.add_subplot(grid[i, 0], sharex=axes[0]) for i in range(1, n_rows)]
    t = ds0["time"].values
    _set_time_scale(axes[0], t)
    logx = axes[0].get_xscale() == "log"
    for j, (ds, name) in enumerate(items):
        color = f"C{j}"
        label = str(ds.attrs.get("scene_name", name)) if len(items) > 1 else None
        for ax, var in zip(axes, names):
            if var not in ds.data_vars:
                continue
            _band(ax, ds["time"].values, _per_replica(ds[var]), color, label=label)
        _drive_panel(axes[-1], ds, logx)
    for ax, var in zip(axes, names):
        ax.set_ylabel(_label(ds0[var]))
        _maybe_log_y(ax, ds0[var].values)
        ax.grid(alpha=0.3)
        ax.tick_params(labelbottom=False)
    _step_lines(axes, ds0, logx)
    if _origin(ds0):
        axes[-1].set_xlabel(_time_label(ds0))
    handles, labels = axes[0].get_legend_handles_labels()
    if labels:
        axes[0].legend(fontsize=8)
    if hist:
        _histogram_panel(fig.add_subplot(grid[:, 1]), *hist[0])
    _title(fig, ds0, None if len(items) == 1 else
           f"{len(items)} runs: " + ", ".join(str(d.attrs.get('scene_name', n))
                                              for d, n in items))
    return fig


def _histogram_panel(ax, ds, name, n_curves=5):
    """The distribution of the state variable at a few output times (log-spaced)."""
    _require(ds, name, "histogram", variables=["histogram", "bin_lower", "bin_upper"])
    h = _per_replica(ds["histogram"])                       # (replica, time, bin)
    edges = np.append(ds["bin_lower"].values, ds["bin_upper"].values[-1])
    width = np.diff(edges)
    t = ds["time"].values
    ok = np.nonzero(np.all(np.isfinite(h), axis=(0, 2)))[0]
    if ok.size == 0:
        raise ValueError(f"{name}: 'histogram' has no finite output time to draw")
    # a few output times evenly spaced in log t (in t when t starts at 0)
    tk = t[ok]
    if tk[0] > 0 and tk[-1] / tk[0] > 100:
        want = np.geomspace(tk[0], tk[-1], n_curves)
        pick = np.unique([np.argmin(np.abs(np.log(tk / w))) for w in want])
    else:
        pick = np.unique(np.round(np.linspace(0, ok.size - 1, n_curves)).astype(int))
    cmap = _cmap("viridis")
    for i, k in enumerate(ok[pick]):
        dens = h[:, k, :] / width
        color = cmap(i / max(len(pick) - 1, 1))
        ax.stairs(dens.mean(axis=0), edges, color=color, lw=1.6, label=f"t = {t[k]:.3g}")
        if dens.shape[0] > 1:
            sd = dens.std(axis=0)
            ax.stairs(dens.mean(axis=0) + sd, edges, baseline=dens.mean(axis=0) - sd,
                      fill=True, color=color, alpha=0.2)
    state = str(ds["bin"].attrs.get("long_name", "state")).replace("bin centre of ", "")
    long = str(ds["histogram"].attrs.get("long_name", ""))
    noun = long.split("bin of ")[-1] if "bin of " in long else state
    ax.set_xlabel(f"{noun} (dimensionless)")
    ax.set_ylabel(f"probability density of {state} (dimensionless)")
    ax.set_title("distribution at a few output times", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def _cmap(name):
    import matplotlib
    return matplotlib.colormaps[name]


# -- Kovacs ----------------------------------------------------------------------------

def _kovacs_target(ds, name):
    """(observable, reference value, T2, label of the reference) for a Kovacs run."""
    steps = _protocol(ds)
    model = _scene(ds).get("model", {})
    drive = _drive_name(ds)
    obs, reaches = None, None
    for p in steps:
        if p.get("kind") == "kovacs":
            obs, reaches = p.get("observable"), p.get("reaches")
        elif isinstance(p.get("until"), dict):
            obs = obs or p["until"].get("observable")
            reaches = p["until"].get("reaches", reaches)
    if obs is None:
        means = [n for n in ("energy", "density", "free_volume") if n in ds.data_vars]
        obs = means[0] if means else "energy"
    _require(ds, name, "kovacs", variables=[obs, "step_start", "drive", "step"], steps=2)
    last = ds.sizes["step"] - 1
    drive_v, step_v = _per_replica(ds["drive"]), _per_replica(ds["step"])
    after = drive_v[step_v == last]
    if after.size == 0:
        raise ValueError(f"{name}: the kovacs figure needs output times after the switch "
                         f"(step {last}); none was written")
    t2 = float(after[0])
    if ds.attrs.get("family") == "glass" and obs == "energy":
        tg = float(model.get("Tg", 1.0))
        if t2 > tg:
            return obs, t2 * tg / (t2 - tg), t2, (f"$E_{{eq}}({drive}_2)$ = "
                                                  f"{drive}$_2$ Tg/({drive}$_2$ - Tg)")
    if reaches is None:
        raise ValueError(f"{name}: the kovacs figure needs the equilibrium value at "
                         f"{drive}2 = {t2:g} (glass family above Tg) or the trigger value "
                         f"'reaches' in the scene")
    return obs, float(reaches), t2, "switching value"


def _kovacs(items):
    fig = Figure(figsize=(12, 6.2), layout="constrained")
    grid = fig.add_gridspec(2, 2, height_ratios=[1.0, 0.55], width_ratios=[1.0, 1.25])
    ax_hist = fig.add_subplot(grid[0, 0])
    ax_drive = fig.add_subplot(grid[1, 0], sharex=ax_hist)
    ax_dep = fig.add_subplot(grid[:, 1])
    for j, (ds, name) in enumerate(items):
        obs, ref, t2, ref_label = _kovacs_target(ds, name)
        color = f"C{j}"
        y = _per_replica(ds[obs])
        ts = _per_replica(ds["step_start"])[:, -1]
        tag = ds.attrs.get("scene_name", name) if len(items) > 1 else obs
        # as written: the whole history, or from the switch on when the scene's output
        # times count from it (times.from_step)
        _band(ax_hist, ds["time"].values, y, color, label=tag)
        ax_hist.axhline(ref, color=color, ls="--", lw=1,
                        label=f"{ref_label} = {ref:.4g}")
        x, after = _after_switch(ds, obs)
        if x is None:
            raise ValueError(f"{name}: the kovacs figure needs finite {obs!r} values "
                             f"after the switch; there are none")
        _band(ax_dep, x, after - ref, color,
              label=f"{tag}: {_sym(ds)}$_2$ = {t2:g}, "
                    f"switch at t = {np.mean(ts):.3g}")
        _drive_panel(ax_drive, ds, logx=True)
        symbol = {"energy": "E"}.get(obs, obs)
    ds0 = items[0][0]
    _set_time_scale(ax_hist, ds0["time"].values)
    _step_lines([ax_hist, ax_drive], ds0, logx=True)
    ax_hist.set_ylabel(_label(ds0[obs]))
    ax_hist.set_title("whole history" if _origin(ds0) == 0 else
                      f"as written: from the start of step {_origin(ds0)} (the switch)",
                      fontsize=10)
    ax_hist.tick_params(labelbottom=False)
    ax_hist.grid(alpha=0.3)
    ax_hist.legend(fontsize=8)
    ax_dep.axhline(0.0, color="k", lw=0.8)
    ax_dep.set_xscale("log")
    ax_dep.set_xlabel(_time_label(ds0, r"$t - t_{sw}$ after the switch"))
    ref_sym = (f"{symbol}$_{{eq}}$({_drive_name(ds0)}$_2$)" if ref_label.startswith("$E_")
               else f"{symbol} at the switch")
    ax_dep.set_ylabel(f"{symbol}(t) - {ref_sym} (dimensionless)")
    ax_dep.set_title(f"Kovacs effect: {symbol} minus {ref_sym}, after the switch",
                     fontsize=10)
    ax_dep.grid(alpha=0.3)
    ax_dep.legend(fontsize=8)
    _title(fig, ds0)
    return fig


# -- Josserand -------------------------------------------------------------------------

def _josserand_info(ds, name):
    obs = "density"
    for p in _protocol(ds):
        if isinstance(p.get("until"), dict):
            obs = p["until"].get("observable", obs)
    _require(ds, name, "josserand", variables=[obs, "step_start", "drive", "step"],
             steps=2)
    # the amplitudes from the scene (outputs may start only at the jump), else from the
    # drive recorded before and after it
    d = _drive_name(ds)
    steps = _protocol(ds)
    ga = gb = None
    if len(steps) == 1 and steps[0].get("kind") == "amplitude_jump":
        ga, gb = steps[0].get(f"{d}_a"), steps[0].get(f"{d}_b")
    elif len(steps) == 2 and all(p.get("kind") == "hold" for p in steps):
        ga, gb = steps[0].get(d), steps[1].get(d)
    if ga is None or gb is None:
        drive_v, step_v = _per_replica(ds["drive"]), _per_replica(ds["step"])
        last = ds.sizes["step"] - 1
        first, after = drive_v[step_v == 0], drive_v[step_v == last]
        if first.size == 0 or after.size == 0:
            raise ValueError(f"{name}: the josserand figure needs the amplitudes before "
                             f"and after the jump: the scene has no amplitude_jump step "
                             f"and there are no output times in both steps 0 and {last}")
        ga, gb = first[0], after[0]
    return obs, float(ga), float(gb)


def _josserand(items):
    info = [(ds, name, *_josserand_info(ds, name)) for ds, name in items]
    info.sort(key=lambda it: it[3])
    ref = None
    for i, (ds, _, _, ga, gb) in enumerate(info if len(info) > 1 else []):
        if np.isclose(ga, gb):
            ref = i
    if ref is None:
        named = [i for i, it in enumerate(info)
                 if "moderate" in str(it[0].attrs.get("scene_name", ""))]
        ref = named[0] if named and len(info) > 1 else (
            len(info) // 2 if len(info) > 2 else None)
    fig = Figure(figsize=(9, 7.5 if ref is not None else 5.5), layout="constrained")
    grid = fig.add_gridspec(2 if ref is not None else 1, 1,
                            height_ratios=[1.0, 0.6] if ref is not None else None)
    ax = fig.add_subplot(grid[0])
    ax_diff = fig.add_subplot(grid[1], sharex=ax) if ref is not None else None
    cmap = _cmap("coolwarm")
    curves = []
    for i, (ds, name, obs, ga, gb) in enumerate(info):
        ts = _per_replica(ds["step_start"])[:, -1]
        x, ys = _after_switch(ds, obs)
        if x is None:
            raise ValueError(f"{name}: the josserand figure needs finite {obs!r} values "
                             f"after the jump; there are none")
        is_ref = i == ref
        color = "k" if is_ref else cmap(0.1 if ga < gb else 0.9)
        label = (f"preparation $\\Gamma_a$ = {ga:g}, then $\\Gamma_b$ = {gb:g}"
                 + (" (reference)" if is_ref else "")
                 + f"; jump at t = {np.mean(ts):.3g}")
        _band(ax, x, ys, color, label=label, ls="--" if is_ref else "-", thin=False)
        curves.append((x, ys, color, ga, is_ref))
    if ax_diff is not None:
        xr_, yr_ = curves[ref][0], np.nanmean(curves[ref][1], axis=0)
        for x, ys, color, ga, is_ref in curves:
            if is_ref:
                continue
            diff = ys - _interp_inside(x, xr_, yr_)
            _band(ax_diff, x, diff, color, label=f"$\\Gamma_a$ = {ga:g}", thin=False)
        ax_diff.axhline(0.0, color="k", ls="--", lw=1, label="reference")
        ax_diff.set_ylabel(textwrap.fill(f"{obs} minus the reference's "
                                         "(dimensionless)", 30))
        ax_diff.set_xlabel(_time_label(info[0][0], r"$t - t_{jump}$ after the jump"))
        ax_diff.grid(alpha=0.3)
        ax_diff.legend(fontsize=8)
        ax.tick_params(labelbottom=False)
    else:
        ax.set_xlabel(_time_label(info[0][0], r"$t - t_{jump}$ after the jump"))
    ax.set_xscale("log")
    ax.set_ylabel(_label(info[0][0][info[0][2]]))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title("after the amplitude jump: memory of the preparation", fontsize=10)
    ds0 = info[ref if ref is not None else 0][0]
    fig.suptitle(f"Josserand amplitude jump: preparations {_sym(ds0)}$_a$ = " + ", ".join(
        f"{it[3]:g}" for it in info) + f", then {_sym(ds0)}$_b$ = "
        f"{info[0][4]:g}\n{_engine_line(ds0)}", fontsize=11)
    return fig


# -- Nowak -----------------------------------------------------------------------------

def _nowak(items):
    ds, name = items[0]
    obs = "density" if "density" in ds.data_vars else (_observables(ds) or ["density"])[0]
    _require(ds, name, "nowak", variables=[obs, "drive", "time"])
    # an output on a stair's end carries that stair's drive (engine convention)
    before = _per_replica(ds["drive"])
    g = np.nanmean(before, axis=0)
    y = _per_replica(ds[obs])
    with _quiet():
        ym, ys = np.nanmean(y, axis=0), np.nanstd(y, axis=0)
    ok = np.isfinite(ym) & np.isfinite(g)
    g, ym, ys = g[ok], ym[ok], ys[ok]
    if g.size < 2:
        raise ValueError(f"{name}: the nowak figure needs at least two output times")

    fig = Figure(figsize=(12, 6), layout="constrained")
    grid = fig.add_gridspec(2, 2, width_ratios=[1.4, 1.0], height_ratios=[1.0, 0.6])
    ax = fig.add_subplot(grid[:, 0])
    ax_t = fig.add_subplot(grid[0, 1])
    ax_d = fig.add_subplot(grid[1, 1], sharex=ax_t)
    if y.shape[0] > 1:
        ax.errorbar(g, ym, yerr=ys, fmt="none", ecolor="0.4", elinewidth=0.8, capsize=2,
                    label=f"std across {y.shape[0]} replicas")
    ax.plot(g, ym, "o", color="k", ms=3.5, zorder=3)
    used = set()
    for k in range(g.size - 1):
        dg = g[k + 1] - g[k]
        color, lab = ((_UP, f"{_sym(ds)} increasing") if dg > 0 else
                      (_DOWN, f"{_sym(ds)} decreasing") if dg < 0 else
                      (_FLAT, f"{_sym(ds)} held"))
        arrow = FancyArrowPatch((g[k], ym[k]), (g[k + 1], ym[k + 1]),
                                arrowstyle="-|>", mutation_scale=13, lw=1.4,
                                color=color, shrinkA=3, shrinkB=3, zorder=2,
                                label=None if lab in used else lab)
        used.add(lab)
        ax.add_patch(arrow)
    ax.plot(g[0], ym[0], "s", color="g", ms=8, zorder=4, label="start")
    ax.plot(g[-1], ym[-1], "*", color="m", ms=12, zorder=4, label="end")
    ax.set_xlabel(_drive_label(ds) + "\n(in force over the interval ending at each "
                                     "output)")
    ax.set_ylabel(_label(ds[obs]))
    ax.set_title("along the cycle (arrows: direction of travel)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    pad_g, pad_y = 0.05 * np.ptp(g), 0.05 * max(np.ptp(ym), 1e-12)
    ax.set_xlim(g.min() - pad_g, g.max() + pad_g)
    ax.set_ylim(ym.min() - pad_y - ys.max(), ym.max() + pad_y + ys.max())

    tt = ds["time"].values
    _band(ax_t, tt, y, "k")
    _set_time_scale(ax_t, tt)
    logx = ax_t.get_xscale() == "log"
    ax_t.set_ylabel(_label(ds[obs], 26))
    ax_t.grid(alpha=0.3)
    ax_t.tick_params(labelbottom=False)
    ax_t.set_title("against time", fontsize=10)
    _drive_panel(ax_d, ds, logx, drive=before, where="pre")
    _title(fig, ds)
    return fig


# -- aging -----------------------------------------------------------------------------

def _aging(items):
    ds, name = items[0]
    _require(ds, name, "aging", variables=["correlation", "t_w", "lag"])
    c = _per_replica(ds["correlation"])                 # (replica, t_w, lag)
    tw, lag = ds["t_w"].values, ds["lag"].values
    fig = Figure(figsize=(12, 5.2), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2, sharey=True)
    cmap = _cmap("viridis")
    drawn = [i for i in range(len(tw)) if np.isfinite(c[:, i, :]).any()]
    if not drawn:
        raise ValueError(f"{name}: 'correlation' has no finite value to draw")
    for i, w in enumerate(tw):
        if i not in drawn:      # t_w at or after the protocol's end: nothing measured
            continue
        color = cmap(i / max(len(tw) - 1, 1) * 0.9)
        label = f"$t_w$ = {w:.3g}"
        _band(ax1, lag, c[:, i, :], color, label=label)
        _band(ax2, lag / w, c[:, i, :], color, label=label)
    for ax in (ax1, ax2):
        ax.set_xscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    ax1.set_xlabel(_time_label(ds, r"lag $t - t_w$"))
    ax2.set_xlabel(r"scaled lag $(t - t_w)/t_w$ (dimensionless)")
    ax1.set_ylabel(_label(ds["correlation"], 40))
    ax1.set_title("against the lag: the older, the slower", fontsize=10)
    ax2.set_title(r"against lag / $t_w$: aging collapse", fontsize=10)
    drive = _per_replica(ds["drive"])
    tg = _scene(ds).get("model", {}).get("Tg")
    state = f"{_drive_name(ds)} = {np.nanmean(drive[:, -1]):g}" + (
        f", Tg = {tg:g}" if tg is not None else "")
    _title(fig, ds, f"{state}; {_engine_line(ds)}")
    return fig


def _statics(items):
    """Statics: one panel per observable group (weight distribution against u = w/<w>
    with the Gamma(N) law of the flat measure; moments, centroid wandering and
    participation against depth on log axes; response profiles; the pile profile)."""
    ds, name = items[0]
    model = _scene(ds).get("model", {})
    panels = []
    if "weight_pdf" in ds:
        panels.append("pdf")
    if any(v in ds for v in ("weight_moment", "centroid_var", "participation",
                             "response_width")):
        panels.append("depth")
    if "response_mean" in ds:
        panels.append("response")
    if "profile" in ds:
        panels.append("profile")
    if not panels:
        raise ValueError(f"{name}: the statics figure needs one of weight_pdf, "
                         f"weight_moment, centroid_var, participation, response_mean or "
                         f"profile; the Dataset has {sorted(ds.data_vars)}")
    fig = Figure(figsize=(5.5 * len(panels), 4.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    for ax, panel in zip(axes, panels):
        if panel == "pdf":
            u = ds["w_bin"].values
            # geometric bins (spacing = "log", the power-law case) get log-log axes
            log = u.min() > 0 and np.allclose(np.diff(np.log(u)), np.log(u[1] / u[0]))
            cmap = _cmap("viridis")
            depths = ds["weight_pdf"].dims[0]
            for i, d in enumerate(ds[depths].values):
                ax.plot(u, ds["weight_pdf"].isel({depths: i}).values, "o-", ms=3,
                        color=cmap(i / max(ds.sizes[depths] - 1, 1) * 0.9),
                        label=f"depth {d:g}")
            law = model.get("q", {}).get("law")
            n = int(model.get("neighbours", 2))
            if law == "flat" and int(model.get("dimension", 1)) == 1:
                from scipy import stats
                ax.plot(u, stats.gamma.pdf(u, n, scale=1.0 / n), "k--",
                        label=f"Gamma({n}): flat-measure limit")
            ax.set_xlabel(r"$u = w / \langle w \rangle$")
            ax.set_ylabel("probability density of u")
            if log:
                ax.set_xscale("log")
                ax.set_yscale("log")
            else:
                ax.set_yscale("log")
            ax.set_title("weight distribution", fontsize=10)
        elif panel == "depth":
            for v in ("weight_moment", "centroid_var", "participation", "response_width"):
                if v not in ds:
                    continue
                da = ds[v]
                if "order" in da.dims:
                    for o in ds["order"].values:
                        ax.plot(da["depth"], da.sel(order=o), label=f"<w^{o:g}>")
                else:
                    x = da[da.dims[0]].values
                    ax.plot(x, da.values, label=v.replace("_", " "))
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("depth")
            ax.set_title("against depth", fontsize=10)
        elif panel == "response":
            r = ds["response_mean"]
            dim = r.dims[0]
            idx = np.unique(np.geomspace(1, r.sizes[dim], 5).astype(int) - 1)
            cmap = _cmap("plasma")
            for n_, i in enumerate(idx):
                ax.plot(r[r.dims[1]], r.isel({dim: i}).values,
                        color=cmap(n_ / max(len(idx) - 1, 1) * 0.9),
                        label=f"{dim} {float(r[dim][i]):g}")
            last = r.isel({dim: idx[-1]}).values
            xs = r[r.dims[1]].values[last > 1e-3 * np.nanmax(last)]
            if xs.size:
                pad = 0.1 * (xs.max() - xs.min() + 1)
                ax.set_xlim(xs.min() - pad, xs.max() + pad)
            ax.set_xlabel(r.dims[1])
            ax.set_ylabel("mean response to a point overload")
            ax.set_title("disorder-averaged response", fontsize=10)
        else:
            x = ds["x"].values
            ax.plot(x, ds["profile"].values, label="profile")
            if "profile_analytic" in ds:
                ax.plot(x, ds["profile_analytic"].values, "k--",
                        label="piecewise-linear solution (D0 = 0)")
            ax.set_xlabel("x (distance from the pile axis)")
            ax.set_ylabel("weight w at the base")
            ax.set_title("weight under the pile: the dip of the arches", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(str(ds.attrs.get("title", name)), fontsize=11)
    return fig


_BUILDERS = {
    "statics": _statics,
    "generic": _generic,
    "compaction": lambda items: _generic(items, "compaction"),
    "kovacs": _kovacs,
    "josserand": _josserand,
    "nowak": _nowak,
    "aging": _aging,
}
