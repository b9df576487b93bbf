"""Tests of the master-equation engine (glassgrain/dynamics/master.py).

References: analytic equilibrium of the exponential trap model (notes, "Granular dynamics
and the trap model"), a dense matrix exponential on small grids, and much finer runs of
the engine itself for the accuracy rule and the convergence orders.
"""

import decimal
import math

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import quad
from scipy.optimize import brentq

from glassgrain import protocol as pr
from glassgrain.dynamics import master, trap
from glassgrain.models.trap import CorrelationOptions, HistogramOptions
from glassgrain.protocol import TriggerError
from glassgrain.saveat import SaveAt

GLASS = trap.Glass(Tg=1.0, tau0=1.0)
GRANULAR = trap.Granular(k=2, phi_max=1.0, A0=3.0, A_exponent=1.0, tau0=1.0)


def with_histogram(times, edges):
    """A SaveAt: the output times and the histogram on ``edges``."""
    edges = tuple(float(e) for e in edges)
    return SaveAt.of(times, histogram=HistogramOptions(edges=edges))


def hold(drive, duration=None, **until):
    if until:
        return pr.Hold(drive, until=pr.Trigger(**until))
    return pr.Hold(drive, duration=duration)


def fine(family, schedule, times, initial_drive=None):
    """A run far finer than any accuracy asked for below (grid and time separately)."""
    grid = master._build_grid(family, schedule, panel_scale=0.25, tail_eps=1e-14,
                              initial_drive=initial_drive)
    return master._integrate(family, grid, schedule, times, steps_per_decade=200,
                             initial_drive=initial_drive)


# -- phi functions ------------------------------------------------------------------------
def phi_exact(k, w):
    """phi_k(w) = (exp(-w) - sum_{j<k} (-w)^j/j!) / (-w)^k in 400-digit decimal arithmetic
    (enough for the cancellation down to w = 1e-30)."""
    with decimal.localcontext() as ctx:
        ctx.prec = 400
        wd = decimal.Decimal(w)
        partial = sum((-wd) ** j / math.factorial(j) for j in range(k))
        return float(((-wd).exp() - partial) / (-wd) ** k)


def test_phi_functions_finite_and_accurate_from_0_to_1e300():
    out = np.empty(5)
    for w in np.concatenate([[0.0], np.logspace(-300, 300, 601)]):
        master._phis(w, out)
        assert np.all(np.isfinite(out)) and np.all(out >= 0.0)
        if w < 1e-30:
            np.testing.assert_allclose(out, [1, 1, 1 / 2, 1 / 6, 1 / 24], rtol=1e-15)
        elif w > 1e30:
            # phi_k(w) -> 1 / ((k-1)! w) for k >= 1.
            np.testing.assert_allclose(out[1:], [1 / w / math.factorial(k - 1)
                                                 for k in (1, 2, 3, 4)], rtol=1e-15)
        else:
            ref = [phi_exact(k, w) for k in range(5)]
            np.testing.assert_allclose(out, ref, rtol=2e-14, atol=0)


# -- glass equilibrium -------------------------------------------------------------------
T_EQ = 2.0


def test_glass_equilibrium_is_stationary_with_constant_activity():
    sched = pr.compile([hold(T_EQ, 1e6)])
    times = np.logspace(-2, 6, 17)
    sol = master.solve(GLASS, sched, times, initial_drive=T_EQ, accuracy=1e-6)
    e_eq = T_EQ * GLASS.Tg / (T_EQ - GLASS.Tg)
    assert np.max(np.abs(sol.mean_state - e_eq)) < 1e-6
    # a_eq = ∫ rho/tau P_eq... = 1 / <tau>_prior, <tau>_prior = tau0 T / (T - Tg).
    a_eq = (T_EQ - GLASS.Tg) / (T_EQ * GLASS.tau0)
    np.testing.assert_allclose(sol.hops, a_eq * times, rtol=1e-6)
    assert np.all(sol.drive == T_EQ) and np.all(sol.step == 0)


def test_glass_from_prior_relaxes_to_equilibrium():
    sched = pr.compile([hold(T_EQ, 1e7)])
    times = np.logspace(-1, 7, 33)
    sol = master.solve(GLASS, sched, times)
    assert np.all(np.diff(sol.mean_state) > 0)
    # Approach to equilibrium is a power law ~ t^-(T/Tg - 1) = 1/t here.
    assert abs(sol.mean_state[-1] - 2.0) < 1e-4
    assert abs(sol.mean_state[-1] - 2.0) < abs(sol.mean_state[-5] - 2.0) / 5


def test_glass_equilibrium_histogram_matches_exponential():
    edges = np.linspace(0.0, 10.0, 11)
    sol = master.solve(GLASS, pr.compile([hold(T_EQ, 100.0)]),
                       with_histogram([0.0, 100.0], edges), initial_drive=T_EQ)
    lam = 1.0 / GLASS.Tg - 1.0 / T_EQ
    ref = np.exp(-lam * edges[:-1]) - np.exp(-lam * edges[1:])
    np.testing.assert_allclose(sol.histogram, np.vstack([ref, ref]), atol=1e-8)


def test_granular_histogram_of_the_prior_with_edges_outside_the_range():
    edges = np.array([-0.5, 0.0, 0.1, 0.25, 0.5, 0.9, 1.0, 1.5])
    sol = master.solve(GRANULAR, pr.compile([hold(1.0, 10.0)]),
                       with_histogram([0.0, 10.0], edges))
    cdf = np.clip(edges / GRANULAR.phi_max, 0.0, 1.0) ** (GRANULAR.k + 1.0)
    np.testing.assert_allclose(sol.histogram[0], np.diff(cdf), rtol=0, atol=1e-12)
    assert sol.histogram[1].sum() == pytest.approx(1.0, abs=1e-6)
    assert sol.histogram[1][0] == 0.0 and sol.histogram[1][-1] == 0.0


def test_glass_equilibrium_correlation_matches_quadrature():
    tw = np.array([0.0, 10.0, 1000.0])
    lags = np.array([0.0, 0.5, 3.0, 30.0, 300.0, 5000.0])
    save = SaveAt.of([2000.0], correlation=CorrelationOptions(t_w=tuple(tw),
                                                              lags=tuple(lags)))
    sol = master.solve(GLASS, pr.compile([hold(T_EQ, 2000.0)]), save, initial_drive=T_EQ)
    lam = 1.0 / GLASS.Tg - 1.0 / T_EQ

    def pi(lag):
        f = lambda e: lam * math.exp(-lam * e) * math.exp(-lag * math.exp(-e / T_EQ))
        return quad(f, 0, np.inf, epsabs=1e-14, epsrel=1e-12, limit=500)[0]

    for iw, t_w in enumerate(tw):
        for il, lag in enumerate(lags):
            if t_w + lag > 2000.0:
                assert np.isnan(sol.correlation[iw, il])
            else:
                assert sol.correlation[iw, il] == pytest.approx(pi(lag), abs=1e-7)


# -- dense reference on fixed cells ------------------------------------------------------
def small_cells(family, b_hi, n=40):
    """n cells on [b_min, b_hi] from prior_tail differences, plus the tail cell."""
    b_min = family.barrier_range()[0]
    edges = np.linspace(b_min, b_hi, n)
    tails = family.prior_tail(edges)
    m = np.append(tails[:-1] - tails[1:], tails[-1])
    b = np.append(0.5 * (edges[:-1] + edges[1:]), b_hi)
    x = family.state_of_barrier(b)
    return master._Grid.from_cells(b, m, x)


def expm_solution(family, grid, segments, times):
    """<x>(t) and hops(t) from expm of the generator [-diag(r) + p0 r^T] per segment,
    augmented with a row accumulating the activity."""
    n = len(grid.b)
    P = np.append(grid.m, 0.0)
    out_mean, out_hops, t0 = [], [], 0.0
    ti = iter(times)
    t_next = next(ti, None)
    for drive, dur in segments:
        r = np.exp(family.log_rate(grid.b, drive))
        A = np.zeros((n + 1, n + 1))
        A[:n, :n] = -np.diag(r) + np.outer(grid.m, r)
        A[n, :n] = r
        while t_next is not None and t_next <= t0 + dur:
            Pt = scipy.linalg.expm(A * (t_next - t0)) @ P
            out_mean.append(Pt[:n] @ grid.x)
            out_hops.append(Pt[n])
            t_next = next(ti, None)
        P = scipy.linalg.expm(A * dur) @ P
        t0 += dur
    return np.array(out_mean), np.array(out_hops)


@pytest.mark.parametrize("family, segments, b_hi", [
    (GLASS, [(0.5, 20.0), (2.0, 200.0)], 12.0),
    (GRANULAR, [(1.0, 50.0), (0.3, 500.0)], 8.0),
])
def test_integrator_matches_matrix_exponential_on_fixed_cells(family, segments, b_hi):
    grid = small_cells(family, b_hi)
    sched = pr.compile([hold(d, dur) for d, dur in segments])
    times = np.array([0.0, 0.01, 0.3, 5.0, 20.0, 21.0, 70.0, 220.0, 550.0])
    times = times[times <= sum(d for _, d in segments)]
    ref_mean, ref_hops = expm_solution(family, grid, segments, times)
    sol = master._integrate(family, grid, sched, times, steps_per_decade=80)
    np.testing.assert_allclose(sol.mean_state, ref_mean, rtol=0, atol=1e-10)
    np.testing.assert_allclose(sol.hops, ref_hops, rtol=1e-10, atol=1e-14)


# -- accuracy rule and convergence -------------------------------------------------------
CASES = {
    "granular": (GRANULAR, pr.compile([hold(1.0, 1e6)]), None),
    "glass_above_Tg": (GLASS, pr.compile([hold(2.0, 1e6)]), None),
    "glass_aging": (GLASS, pr.compile([hold(0.5, 1e6)]), None),
    "glass_quench": (GLASS, pr.compile([hold(0.3, 1e6)]), 3.0),
    "glass_two_holds": (GLASS, pr.compile([hold(0.5, 1e3), hold(2.0, 1e6)]), None),
}
TIMES = np.logspace(-3, 6, 10)


@pytest.mark.parametrize("name", sorted(CASES))
def test_accuracy_rule_is_honest(name):
    family, sched, init = CASES[name]
    ref = fine(family, sched, TIMES, init)
    for acc in (1e-4, 1e-6):
        sol = master.solve(family, sched, TIMES, initial_drive=init, accuracy=acc)
        assert np.max(np.abs(sol.mean_state - ref.mean_state)) < acc


def fitted_order(hs, errs):
    return np.polyfit(np.log(hs), np.log(errs), 1)[0]


@pytest.mark.parametrize("name", ["granular", "glass_aging", "glass_quench"])
def test_time_convergence_order(name):
    """Refining the time step alone: global order within [3, 5] (classical order 6,
    reduced on the stiff spectrum to about the stage order 4; measured 3.3 to 4.1)."""
    family, sched, init = CASES[name]
    grid = master._build_grid(family, sched, panel_scale=1.0, tail_eps=1e-12,
                              initial_drive=init)
    run = lambda spd: master._integrate(family, grid, sched, TIMES, steps_per_decade=spd,
                                        initial_drive=init).mean_state
    ref = run(1000)
    spds = np.array([8, 12, 16, 24, 32])
    errs = [np.max(np.abs(run(s) - ref)) for s in spds]
    assert 3.0 <= fitted_order(1.0 / spds, errs) <= 5.0


@pytest.mark.parametrize("name", ["granular", "glass_above_Tg", "glass_aging"])
def test_grid_convergence_order(name):
    """Refining the panels alone: order 2 * NODES_PER_PANEL = 8, band [6.5, 9.5]
    (measured 7.3 granular, 7.8 glass above Tg, 8.1 aging glass)."""
    family, sched, init = CASES[name]
    run = lambda ps: master._integrate(
        family, master._build_grid(family, sched, panel_scale=ps, tail_eps=1e-12,
                                   initial_drive=init),
        sched, TIMES, steps_per_decade=60, initial_drive=init).mean_state
    ref = run(0.12)
    scales = np.array([1.0, 0.7, 0.5, 0.35])
    errs = [np.max(np.abs(run(s) - ref)) for s in scales]
    assert 6.5 <= fitted_order(scales, errs) <= 9.5


# -- extreme rates -------------------------------------------------------------------------
def march(family, grid, segments, spd):
    """Step the kernel by hand over geometric steps, checking after every step that P
    is finite, non-negative and normalised to 1e-12 (what the driver does not expose)."""
    P, work, na = grid.m.copy(), np.empty_like(grid.m), grid.n_active
    worst = 0.0
    for drive, duration in segments:
        r = np.exp(family.log_rate(grid.b, drive))
        ts = np.concatenate([[0.0], np.geomspace(1e-3 / max(r[:na].max(), 1e-300),
                                                 duration, int(spd * 12))])
        for h in np.diff(ts):
            master._step(P, r, grid.m, grid.x, na, h, master._NODES, work)
            P, work = work, P
            assert np.all(np.isfinite(P)) and np.all(P >= 0.0)
            worst = max(worst, abs(P[:na].sum() - 1.0))
    assert worst < 1e-12
    return P


def check_outputs(sol, nt):
    assert np.all(np.isfinite(sol.mean_state)) and np.all(np.isfinite(sol.hops))
    assert np.all(np.isfinite(sol.histogram)) and np.all(sol.histogram >= 0.0)
    # The histogram is its own quadrature (passive nodes), exact only to the accuracy.
    np.testing.assert_allclose(sol.histogram.sum(axis=1), np.ones(nt), rtol=0, atol=1e-6)


def test_no_overflow_granular_large_A():
    """A0 = 1e4: after an active hold at A = 1, A/phi reaches 1e4 to 3e5 on the grid."""
    fam = trap.Granular(k=2, phi_max=1.0, A0=1e4, A_exponent=1.0)
    segments = [(1e4, 1e4), (1.0, 1e4)]
    sched = pr.compile([hold(d, dur) for d, dur in segments])
    times = np.append(np.logspace(-2, 4.3, 24), 2e4)
    sol = master.solve(fam, sched, with_histogram(times, np.linspace(0.0, 1.0, 21)))
    check_outputs(sol, len(times))
    frozen = times > 1e4
    # At A/phi >= 1e4 nothing hops any more: the state is frozen.
    assert np.ptp(sol.mean_state[frozen]) < 1e-12
    assert np.ptp(sol.hops[frozen]) < 1e-12
    grid = master._build_grid(fam, sched, panel_scale=0.7, tail_eps=1e-9)
    march(fam, grid, segments, 20)


def test_no_overflow_glass_low_temperature():
    """T = 1e-3 after a hold at T = 0.03 that populates E up to 1: E/T up to 1e3."""
    segments = [(0.03, 1e6), (1e-3, 1e6)]
    sched = pr.compile([hold(d, dur) for d, dur in segments])
    times = np.append(np.logspace(-3, 6.3, 30), 2e6)
    sol = master.solve(GLASS, sched, with_histogram(times, np.linspace(0.0, 60.0, 31)))
    assert sol.grid["b_max"] > 1.0
    check_outputs(sol, len(times))
    grid = master._build_grid(GLASS, sched, panel_scale=0.7, tail_eps=1e-9)
    P = march(GLASS, grid, segments, 20)
    assert P[-1] > 0.5          # most subsystems sit in the (frozen) lumped tail


def test_kernel_with_rates_from_1e_minus_300_to_1e3():
    n = 200
    b = np.linspace(0.0, 1.0, n)
    r = np.exp(np.linspace(math.log(1e3), math.log(1e-300), n))
    m = np.full(n, 1.0 / n)
    P, work = m.copy(), np.empty(n)
    for h in np.geomspace(1e-9, 1e300, 400):
        dh, mean = master._step(P, r, m, b, n, h, master._NODES, work)
        P, work = work, P
        assert math.isfinite(dh) and math.isfinite(mean) and dh >= 0.0
        assert np.all(np.isfinite(P)) and np.all(P >= 0.0)
        assert abs(P.sum() - 1.0) < 1e-12


# -- triggers ------------------------------------------------------------------------------
def test_trigger_switch_time_matches_dense_reference():
    grid = small_cells(GLASS, 12.0)
    sched = pr.compile([hold(0.5, observable="energy", reaches=2.0), hold(2.0, 10.0)])
    rtol = 1e-10
    sol = master._integrate(GLASS, grid, sched, [0.0], steps_per_decade=100,
                            trigger_rtol=rtol)
    t_switch = sol.step_start[1]
    n = len(grid.b)
    r = np.exp(GLASS.log_rate(grid.b, 0.5))
    M = -np.diag(r) + np.outer(grid.m, r)
    energy = lambda t: (scipy.linalg.expm(M * t) @ grid.m) @ grid.x - 2.0
    t_ref = brentq(energy, 1.0, 1e6, xtol=1e-14 * t_switch, rtol=1e-15)
    assert n == 40
    assert abs(t_switch - t_ref) <= 2 * rtol * t_ref
    assert sol.end_time == pytest.approx(t_switch + 10.0, rel=1e-15)


def test_trigger_in_solve_agrees_with_fine_run():
    sched = pr.compile([hold(0.5, observable="energy", reaches=2.0), hold(2.0, 10.0)])
    coarse = master.solve(GLASS, sched, [0.0])
    ref = fine(GLASS, sched, [0.0])
    # E rises like T log t there, so dt/t ~ dE / T: an error 1e-6 in E is 2e-6 in t.
    assert coarse.step_start[1] == pytest.approx(ref.step_start[1], rel=1e-5)
    assert np.all(np.diff(coarse.step_start) > 0)


def test_unreachable_trigger_beyond_equilibrium_raises():
    # From equilibrium at T = 1.5 (E = 3), a hold at T = 2 relaxes towards E = 2: a
    # target of 1.5 lies beyond that equilibrium on the far side.
    sched = pr.compile([hold(2.0, observable="energy", reaches=1.5)])
    with pytest.raises(TriggerError,
                       match=r"protocol\[0\]\.until: energy never reaches 1.5 .*value 2"):
        master.solve(GLASS, sched, [0.0], initial_drive=1.5)


def test_trigger_not_fired_within_max_duration_raises():
    sched = pr.compile([pr.Hold(2.0, until=pr.Trigger("energy", 3.5, max_duration=1e3))])
    with pytest.raises(TriggerError,
                       match=r"protocol\[0\]\.until: energy did not reach 3.5 within"):
        master.solve(GLASS, sched, [0.0], initial_drive=1.5)


def test_trigger_unknown_observable_raises():
    sched = pr.compile([hold(2.0, observable="density", reaches=1.0)])
    with pytest.raises(TriggerError, match=r"protocol\[0\]\.until\.observable.*energy"):
        master.solve(GLASS, sched, [0.0])


# -- protocol bookkeeping ------------------------------------------------------------------
@pytest.mark.parametrize("family, drive", [(GLASS, 0.7), (GRANULAR, 1.0)])
def test_splitting_a_hold_changes_nothing(family, drive):
    times = np.array([0.0, 1.0, 30.0, 300.0, 500.0, 1000.0])
    one = master.solve(family, pr.compile([hold(drive, 1000.0)]), times)
    two = master.solve(family, pr.compile([hold(drive, 300.0), hold(drive, 700.0)]), times)
    np.testing.assert_allclose(two.mean_state, one.mean_state, rtol=0, atol=1e-13)
    np.testing.assert_allclose(two.hops, one.hops, rtol=1e-12)
    # an output on a boundary belongs to the step that ends there
    assert list(two.step) == [0, 0, 0, 0, 1, 1]
    np.testing.assert_array_equal(two.step_start, [0.0, 300.0])


def test_outputs_after_end_and_drive_coordinates():
    sched = pr.compile([hold(0.5, 10.0), hold(2.0, 10.0)])
    times = np.array([0.0, 5.0, 10.0, 20.0, 25.0])
    sol = master.solve(GLASS, sched, times)
    # the output at t = 10 lies on the boundary: it belongs to the step that ends there
    np.testing.assert_array_equal(sol.drive[:4], [0.5, 0.5, 0.5, 2.0])
    np.testing.assert_array_equal(sol.step, [0, 0, 0, 1, -1])
    assert np.isnan(sol.drive[4]) and np.isnan(sol.mean_state[4]) and np.isnan(sol.hops[4])
    assert sol.end_time == 20.0 and sol.mean_state[0] == pytest.approx(GLASS.Tg, abs=1e-7)
    assert all(isinstance(v, (int, float)) for v in sol.grid.values())


def test_equilibrium_start_without_equilibrium_is_an_error():
    with pytest.raises(ValueError, match="no equilibrium"):
        master.solve(GRANULAR, pr.compile([hold(1.0, 10.0)]), [0.0], initial_drive=1.0)
    with pytest.raises(ValueError, match="no equilibrium"):
        master.solve(GLASS, pr.compile([hold(1.0, 10.0)]), [0.0], initial_drive=0.5)


def test_progress_reports_fractions_up_to_one():
    seen = []
    master.solve(GRANULAR, pr.compile([hold(1.0, 1e6)]), [1e6], progress=seen.append)
    assert seen and seen[-1] == 1.0
    assert all(0.0 <= f <= 1.0 for f in seen) and np.all(np.diff(seen) >= 0)
