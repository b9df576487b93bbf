"""The memory experiments of the notes ("Slow compaction"), reproduced from the shipped
protocol files: the Kovacs hump, the Josserand amplitude jump and the Nowak cycle.

Each effect is checked on the master engine (exact curves) and, where a stochastic run
of a few seconds resolves it, on the stochastic engine with a bound from the replicas'
standard error.
"""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
from scipy import stats

import glassgrain

PROTOCOLS = pathlib.Path(__file__).resolve().parents[1] / "protocols"
# Overall two-sided p of each statistical check (DESIGN.md: p > 1e-3 to pass).
P_FAIL = 1e-3


def _scene(name):
    return glassgrain.load_scene(PROTOCOLS / f"{name}.toml")


def _eq_energy(T, Tg=1.0):
    return T * Tg / (T - Tg)


def _kovacs_departure(ds, T2):
    """E(t) - E_eq(T2) after the switch (the shipped scene counts time from it)."""
    return ds["energy"] - _eq_energy(T2)


# -- Kovacs ----------------------------------------------------------------------------

@pytest.mark.parametrize("T1", [1.2, 1.1])
def test_kovacs_hump_is_single_and_returns_to_equilibrium_master(T1):
    """After the switch the energy leaves E_eq(T2) although it started there, goes
    through one extremum and relaxes back: the energy alone does not fix the state."""
    scene = _scene("kovacs_glass")
    ds = glassgrain.run(scene, overrides={"protocol[0].T1": T1}, engine="master")
    dep = _kovacs_departure(ds, scene.protocol[0].T2).values
    extremum = dep[np.argmax(np.abs(dep))]
    # the first output, 0.01 after the switch, is still at E_eq(T2)
    assert abs(dep[0]) < 0.01 * abs(extremum)
    slope_signs = np.sign(np.diff(dep))
    slope_signs = slope_signs[slope_signs != 0]
    changes = np.count_nonzero(np.diff(slope_signs))
    assert changes == 1, f"{changes} extrema in the Kovacs departure"
    assert abs(extremum) > 0.1
    assert abs(dep[-1]) < 0.1 * abs(extremum), "no return towards equilibrium"


def test_kovacs_hump_grows_with_the_depth_of_the_quench_master():
    scene = _scene("kovacs_glass")
    depths = []
    for T1 in (1.3, 1.2, 1.1):
        ds = glassgrain.run(scene, overrides={"protocol[0].T1": T1}, engine="master")
        depths.append(np.max(np.abs(_kovacs_departure(ds, scene.protocol[0].T2).values)))
    assert depths[0] < depths[1] < depths[2], depths


def test_kovacs_hump_stochastic_matches_master_and_grows_with_quench():
    """Stochastic engine, 8 replicas of 2e4 traps, first 300 time units after the switch:
    the hump is resolved (its extremum many standard errors from zero) and is deeper for
    the deeper quench; one-sided comparison by Welch's t at p = 1e-3."""
    scene = _scene("kovacs_glass")
    small = {"protocol[0].duration": 300.0, "run.times": {"log": [1.0, 300.0, 16],
                                                          "from_step": 1}}
    extrema = {}
    for T1 in (1.3, 1.1):
        over = dict(small, **{"protocol[0].T1": T1})
        ds = glassgrain.run(scene, overrides=over, engine="stochastic", replicas=8,
                            subsystems=20_000, seed=17)
        dep = _kovacs_departure(ds, scene.protocol[0].T2).values       # (replica, time)
        ref = _kovacs_departure(glassgrain.run(scene, overrides=over, engine="master"),
                                scene.protocol[0].T2).values
        j = int(np.argmax(np.abs(ref)))
        se = dep[:, j].std(ddof=1) / np.sqrt(dep.shape[0])
        t_crit = stats.t.ppf(1 - P_FAIL / 2, dep.shape[0] - 1)
        assert abs(dep[:, j].mean() - ref[j]) < t_crit * se, (T1, dep[:, j].mean(), ref[j])
        assert abs(dep[:, j].mean()) > 10 * se
        extrema[T1] = np.abs(dep[:, j])
    res = stats.ttest_ind(extrema[1.1], extrema[1.3], equal_var=False, alternative="greater")
    assert res.pvalue < P_FAIL, res


# -- Josserand -------------------------------------------------------------------------

def _josserand(name, engine, **kw):
    ds = glassgrain.run(_scene(f"josserand_{name}"), engine=engine, **kw)
    return ds["density"]


def test_josserand_memory_master():
    """All three packings have density 0.6 at the jump to Gamma = 1. The weakly prepared
    one first dilates; the strongly prepared one compacts faster than the reference
    (moderate) one right after the jump."""
    weak, moderate, strong = (_josserand(n, "master") for n in ("weak", "moderate", "strong"))
    t = weak["time"].values
    early = t <= 10.0
    assert weak.values[early].min() < 0.6 - 1e-3, "weak preparation does not dilate"
    assert np.all(np.diff(moderate.values) >= -1e-12), "reference does not compact"
    gain_strong = strong.values[early] - 0.6
    gain_moderate = moderate.values[early] - 0.6
    assert np.all(gain_strong[1:] > gain_moderate[1:])
    # the memory fades: long after the jump the three curves come together
    spread_end = np.ptp([weak.values[-1], moderate.values[-1], strong.values[-1]])
    spread_mid = np.ptp([c.values[t <= 1e2][-1] for c in (weak, moderate, strong)])
    assert spread_end < 0.5 * spread_mid


def test_josserand_memory_stochastic():
    """Same effects with the stochastic engine: 8 replicas of 2e4 traps; the weak
    packing's density dip 10 taps after the jump and the strong packing's lead over the
    reference are many standard errors (replica spread) from zero: one-sided Student t
    at p = 1e-3 each (the sign of each effect is the prediction)."""
    kw = dict(replicas=8, subsystems=20_000, seed=5,
              overrides={"protocol[0].duration": 10.0,
                         "run.times": {"log": [0.01, 10.0, 7], "from_step": 1}})
    weak, moderate, strong = (_josserand(n, "stochastic", **kw).values
                              for n in ("weak", "moderate", "strong"))
    t_crit = stats.t.ppf(1 - P_FAIL, 7)

    def se(a):
        return a.std(ddof=1) / np.sqrt(a.size)

    dip = weak[:, -1] - weak[:, 0]
    assert dip.mean() < -t_crit * se(dip), dip
    lead = (strong[:, -1] - strong[:, 0]) - (moderate[:, -1] - moderate[:, 0])
    assert lead.mean() > t_crit * np.hypot(se(strong[:, -1] - strong[:, 0]),
                                           se(moderate[:, -1] - moderate[:, 0])), lead


# -- Nowak -----------------------------------------------------------------------------

def _branches(ds):
    """(Gamma, density) on the first rise and on the first descent of the cycle."""
    g = np.asarray(ds["drive"].values)
    if g.ndim == 2:     # a fixed schedule: every replica sees the same drive
        g = g[0]
    rho = np.asarray(ds["density"].values)
    top = int(np.argmax(g))
    bottom = top + int(np.argmin(g[top:]))
    return (g[:top + 1], rho[..., :top + 1]), (g[top:bottom + 1], rho[..., top:bottom + 1])


def test_nowak_descending_branch_lies_above_the_rising_one_master():
    ds = glassgrain.run(_scene("nowak_cycle"), engine="master")
    (g_up, up), (g_down, down) = _branches(ds)
    below = g_up < g_up.max()
    down_at_up = np.interp(g_up[below], g_down[::-1], down[::-1])
    assert np.all(down_at_up > up[below]), "the cycle is not irreversible"
    # the gap closes towards the top of the cycle, where the branches meet
    gap = down_at_up - up[below]
    assert gap[0] > 5 * gap[-1]


def test_nowak_descending_branch_lies_above_the_rising_one_stochastic():
    scene = _scene("nowak_cycle")
    ds = glassgrain.run(scene, engine="stochastic", replicas=4, subsystems=5_000, seed=2,
                        overrides={"protocol[0].duration": 100.0, "protocol[0].repeats": 1,
                                   "run.times": {"linear": [100.0, 2100.0, 21]}})
    (g_up, up), (g_down, down) = _branches(ds)
    # compare at the stairs below the top visited on both branches
    for g in g_up[g_up < g_up.max()][:5]:
        u = up[:, g_up == g][:, 0]
        d = down[:, g_down == g][:, 0]
        diff = d - u
        t_crit = stats.t.ppf(1 - P_FAIL / (2 * 5), 3)
        assert diff.mean() > t_crit * diff.std(ddof=1) / 2, (g, diff)
