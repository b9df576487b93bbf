"""glassgrain.plot: a figure for every shipped scene from both engines, saved and checked
not to be blank; the Josserand, Nowak and aging figures' contents; clear errors for a
Dataset that lacks what a figure needs; the atomic save and ``main`` for the CLI."""

from __future__ import annotations

import pathlib

import matplotlib

matplotlib.use("Agg")

import matplotlib.image as mpimg  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import FancyArrowPatch  # noqa: E402

import glassgrain  # noqa: E402
from glassgrain import plot  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
from conftest import DYNAMICS_SCENES

PROTOCOLS = DYNAMICS_SCENES       # the trap-model scenes; statics: test_statics_scenes.py
IDS = [p.stem for p in PROTOCOLS]
ENGINES = ("master", "stochastic")

DURATION_CAP = 1.0e4      # fixed-duration steps are cut to this for the stochastic runs
DPI = 60                  # small images: the tests check content, not looks
EXPECTED_KIND = {"aging": "aging", "compaction": "compaction", "josserand": "josserand",
                 "kovacs": "kovacs", "nowak": "nowak"}


def _small_overrides(scene):
    """Cut fixed durations to DURATION_CAP and, where the protocol has a fixed end, put 31
    log-spaced output times on the shortened protocol (triggered ones keep their times;
    outputs after the shortened end are nan, which the figures must tolerate)."""
    over = {}
    for i, step in enumerate(scene.table["protocol"]):
        if "duration" in step and step["duration"] > DURATION_CAP:
            over[f"protocol[{i}].duration"] = DURATION_CAP
    sched = scene.schedule
    if not sched.has_triggers:
        end = float(np.minimum(sched.duration, DURATION_CAP).sum())
        over["run.times"] = {"log": [end * 1e-3, end, 31]}
    return over


_CACHE = {}


def dataset(stem, engine):
    """The Dataset of a shipped scene: as shipped with the master engine, or small with
    the stochastic one (3 replicas of 500 subsystems). Cached across tests."""
    key = (stem, engine)
    if key not in _CACHE:
        scene = glassgrain.load_scene(ROOT / "protocols" / f"{stem}.toml")
        if engine == "master":
            _CACHE[key] = glassgrain.run(scene, engine="master")
        else:
            _CACHE[key] = glassgrain.run(scene, engine="stochastic", replicas=3,
                                         subsystems=500, seed=1,
                                         overrides=_small_overrides(scene))
    return _CACHE[key]


def drawn_stats(path):
    """(pixel std, distinct colours, fraction of coloured pixels) of a PNG."""
    rgb = mpimg.imread(path)[..., :3]
    q = np.round(rgb * 255).astype(np.uint8).reshape(-1, 3)
    coloured = (rgb.max(axis=-1) - rgb.min(axis=-1)) > 0.15
    return float(rgb.std()), len(np.unique(q, axis=0)), float(coloured.mean())


def assert_not_blank(path):
    std, colours, coloured = drawn_stats(path)
    assert std > 0.05, f"{path}: pixel std {std:.3g}: blank"
    assert colours > 50, f"{path}: only {colours} distinct colours"
    # an empty set of axes has grey ticks and text but no coloured curve
    assert coloured > 0.002, f"{path}: {coloured:.2%} coloured pixels: no curves drawn"


def _kind_for(stem):
    return next(k for prefix, k in EXPECTED_KIND.items() if stem.startswith(prefix))


# -- every shipped scene, both engines -------------------------------------------------

def test_there_are_shipped_protocols():
    assert len(PROTOCOLS) >= 5


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("path", PROTOCOLS, ids=IDS)
def test_every_scene_gives_a_drawn_figure(path, engine, tmp_path):
    ds = dataset(path.stem, engine)
    fig = plot.figure(ds)
    assert isinstance(fig, Figure)
    out = plot.save(fig, tmp_path / f"{path.stem}-{engine}.png", dpi=DPI)
    assert out.is_file()
    assert_not_blank(out)
    assert ds.attrs["title"] in fig.get_suptitle() or path.stem.startswith("josserand")
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]   # no temp left


@pytest.mark.parametrize("path", PROTOCOLS, ids=IDS)
def test_kind_is_detected_from_the_scene(path):
    assert plot.detect_kind([dataset(path.stem, "master")]) == _kind_for(path.stem)


def test_blank_check_can_fail(tmp_path):
    empty = Figure()
    empty.add_subplot()
    out = plot.save(empty, tmp_path / "empty.png")
    with pytest.raises(AssertionError):
        assert_not_blank(out)


@pytest.mark.parametrize("engine", ENGINES)
def test_generic_figure_has_log_time_drive_panel_and_histogram(engine):
    ds = dataset("compaction_granular", engine)
    fig = plot.figure(ds, kind="generic")
    axes = fig.axes
    n_obs = len([v for v in ("density", "free_volume", "activity") if v in ds])
    # observables, the drive, the histogram panel
    assert len(axes) == n_obs + 2
    assert all(ax.get_xscale() == "log" for ax in axes[:n_obs + 1])
    assert "tap intensity" in axes[n_obs].get_ylabel()
    assert "free volume" in axes[-1].get_xlabel()
    assert all("dimensionless" in ax.get_ylabel() for ax in axes)
    if engine == "stochastic":
        assert axes[0].collections, "no replica band"


# -- Josserand -------------------------------------------------------------------------

@pytest.mark.parametrize("engine", ENGINES)
def test_josserand_figure_with_three_preparations(engine, tmp_path):
    items = [dataset(f"josserand_{w}", engine) for w in ("weak", "moderate", "strong")]
    fig = plot.figure(items)
    main_ax = fig.axes[0]
    assert main_ax.get_xscale() == "log"
    assert "after the jump" in fig.axes[-1].get_xlabel()
    labels = [t.get_text() for t in main_ax.get_legend().get_texts()]
    assert len(labels) == 3
    for gamma in ("0.6", "1", "2"):
        assert any(f"= {gamma}," in s for s in labels), (gamma, labels)
    ref = [s for s in labels if "reference" in s]
    assert len(ref) == 1 and "$\\Gamma_a$ = 1," in ref[0]
    dashed = [ln for ln in main_ax.get_lines() if ln.get_linestyle() == "--"]
    assert len(dashed) == 1
    # the curves start after the jump: every x is t - t_switch > 0
    assert all(np.all(ln.get_xdata() > 0) for ln in main_ax.get_lines())
    assert_not_blank(plot.save(fig, tmp_path / "josserand.png", dpi=DPI))


# -- Nowak -----------------------------------------------------------------------------

@pytest.mark.parametrize("engine", ENGINES)
def test_nowak_figure_has_arrows_both_ways(engine):
    ds = dataset("nowak_cycle", engine)
    fig = plot.figure(ds)
    ax = fig.axes[0]
    arrows = [p for p in ax.patches if isinstance(p, FancyArrowPatch)]
    n = int(np.isfinite(ds["density"].values).all(axis=0).sum()
            if "replica" in ds.dims else np.isfinite(ds["density"].values).sum())
    assert len(arrows) == n - 1
    colours = {matplotlib.colors.to_hex(a.get_edgecolor()) for a in arrows}
    assert {plot._UP, plot._DOWN} <= colours
    assert "tap intensity" in ax.get_xlabel()


def test_nowak_density_is_paired_with_the_stair_that_produced_it():
    """Outputs fall on stair ends; an output on a boundary belongs to the stair that ends
    there, so the drive coordinate pairs each density with the stair that produced it."""
    ds = dataset("nowak_cycle", "master")
    scene = glassgrain.load_scene(ROOT / "protocols" / "nowak_cycle.toml")
    stairs = scene.schedule.drive
    np.testing.assert_allclose(ds["drive"].values, stairs[:ds.sizes["time"]])


# -- aging -----------------------------------------------------------------------------

def test_aging_figure_collapses_on_lag_over_tw():
    ds = dataset("aging_glass", "master")
    fig = plot.figure(ds)
    raw, scaled = fig.axes[:2]
    assert raw.get_xscale() == scaled.get_xscale() == "log"
    tw = ds["t_w"].values
    lines = raw.get_lines()
    assert len(lines) == len(tw)
    for ln, ln2, w in zip(lines, scaled.get_lines(), tw):
        np.testing.assert_allclose(ln2.get_xdata(), ln.get_xdata() / w)


# -- Kovacs ----------------------------------------------------------------------------

def test_kovacs_departure_is_measured_from_the_equilibrium_at_T2():
    ds = dataset("kovacs_glass", "master")
    fig = plot.figure(ds)
    dep = fig.axes[-1]
    assert dep.get_xscale() == "log"
    curve = max(dep.get_lines(), key=lambda ln: len(ln.get_xdata()))   # not the y = 0 line
    x, y = curve.get_xdata(), curve.get_ydata()
    t_abs, e = ds["time_absolute"].values, ds["energy"].values
    ts = float(ds["step_start"].values[-1])
    keep = (t_abs > ts) & np.isfinite(e)
    t2 = float(ds["drive"].values[-1])
    np.testing.assert_allclose(x, t_abs[keep] - ts, rtol=1e-9)
    np.testing.assert_allclose(y, e[keep] - t2 / (t2 - 1.0))     # Tg = 1


# -- errors ----------------------------------------------------------------------------

def test_missing_variable_raises_naming_it(tmp_path):
    ds = dataset("aging_glass", "master").drop_vars("correlation")
    with pytest.raises(ValueError, match="correlation"):
        plot.figure(ds, kind="aging")
    path = tmp_path / "no_energy.nc"
    glassgrain.write_netcdf(dataset("kovacs_glass", "master").drop_vars("energy"), path)
    with pytest.raises(ValueError, match="energy") as info:
        plot.main([path], tmp_path / "fig.png", kind="kovacs")
    assert str(path) in str(info.value)
    assert not (tmp_path / "fig.png").exists()


def test_a_single_step_run_has_no_switch_for_kovacs():
    with pytest.raises(ValueError, match="step"):
        plot.figure(dataset("compaction_granular", "master"), kind="kovacs")


def test_unknown_kind_and_missing_file(tmp_path):
    with pytest.raises(ValueError, match="unknown figure kind"):
        plot.figure(dataset("kovacs_glass", "master"), kind="spaghetti")
    with pytest.raises(ValueError, match="no such file"):
        plot.main([tmp_path / "absent.nc"])


# -- main and save ---------------------------------------------------------------------

def test_main_reads_files_and_writes_next_to_the_first(tmp_path):
    paths = []
    for w in ("weak", "moderate", "strong"):
        p = tmp_path / f"josserand_{w}.nc"
        glassgrain.write_netcdf(dataset(f"josserand_{w}", "master"), p)
        paths.append(p)
    out = plot.main(paths)
    assert out == tmp_path / "josserand_weak.png"
    assert_not_blank(out)
    assert sorted(p.suffix for p in tmp_path.iterdir()) == [".nc"] * 3 + [".png"]


def test_save_replaces_atomically_and_leaves_no_temp_on_failure(tmp_path, monkeypatch):
    target = tmp_path / "fig.png"
    target.write_bytes(b"old")
    fig = plot.figure(dataset("kovacs_glass", "master"))

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(fig, "savefig", broken)
    with pytest.raises(RuntimeError):
        plot.save(fig, target)
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["fig.png"]
    monkeypatch.undo()
    plot.save(fig, target)
    assert_not_blank(target)
    with pytest.raises(ValueError, match="does not exist"):
        plot.save(fig, tmp_path / "nowhere" / "fig.png")
