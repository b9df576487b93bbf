"""Tests of the continuum scalar model and the biased pile (glassgrain/statics/continuum.py).

Physics: notes section "The Scalar Model II" -- eq. (liudiff), the Ito reading
(G = G0, eqs. Q1-Q2), the Stratonovich renormalised diffusion (eq. Dchapeau) and the
biased pile, eqs. (epe)-(eps).  The renormalised constant tested is
``D_R = D0 + sigma^2 g_x(0) / 2 = D0 + sigma^2 Lambda / (2 pi)`` (the module docstring
derives it and explains why the notes' literal ``sigma^2 Lambda / 2`` is pi times too big;
test_stratonovich_rejects_ito_and_the_notes_literal_coefficient checks that numerically).

References used:
* exact Gaussian cubature of the kernel's one-step mean operator: one Heun step is a
  quadratic polynomial in the noise, so E[f(z)] = f(0) + sum_m [(f(e_m) + f(-e_m))/2 - f(0)]
  is exact; the n-step mean is its n-th power (steps are independent), so these numbers
  are the scheme's exact D_R and fourth cumulant, to rounding;
* Monte Carlo ensembles (fixed seeds) for the full stochastic pipeline, with z-tests at
  |z| < 4 (two-sided p = 6e-5 each; under Bonferroni over the ~10 z-tests here the
  family-wise p stays > 1e-3);
* the piecewise-linear D0 = 0 pile profile of eq. (eps).

Validation: a bad parameter or option is a FieldError naming its path; the models are
frozen and compute returns its results without storing them on the model.
"""

import dataclasses
import math

import numpy as np
import pytest

from glassgrain.errors import FieldError
from glassgrain.output import Result, make_dataset
from glassgrain.statics import continuum as C
from glassgrain.statics import continuum_kernel as CK
from glassgrain.statics.continuum import ScalarContinuum, ScalarPile, pile_profile_analytic

Z = 4.0
BASE = dict(D0=0.5, sigma=0.8, correlation_length=1.0, width=64.0, depth=32.0, n_depths=16)


def one_step_mean(model):
    """The kernel's exact one-step mean response to a unit point load (Gaussian cubature);
    returns (mean field, D = mu2 / (2 dt), kappa4 / dt, mu1, mu0)."""
    n, M = model.n_cells, model.n_modes
    K = 2 * M + 1
    zs = np.vstack([np.zeros(K), np.eye(K), -np.eye(K)])
    noise = C._synth(zs, n, M, model.width) * model.sigma * math.sqrt(model.step)
    k1, k2, tmp = np.empty(n), np.empty(n), np.empty(n)
    out = np.empty((len(zs), n))
    for r in range(len(zs)):
        w = np.zeros(n)
        g = np.zeros(n)
        g[n // 2] = 1.0 / model.dx
        CK.advance(w, g, noise[r:r + 1], model.step, model.dx, model.D0, 0.0,
                   model.reading == "stratonovich", k1, k2, tmp)
        out[r] = g
    f0 = out[0]
    mean = f0 + ((out[1:K + 1] + out[K + 1:]) / 2 - f0).sum(0)
    x = (np.arange(n) - n // 2) * model.dx
    mu0, mu1 = mean.sum() * model.dx, (x * mean).sum() * model.dx
    mu2, mu4 = (x ** 2 * mean).sum() * model.dx, (x ** 4 * mean).sum() * model.dx
    return mean, mu2 / (2 * model.step), (mu4 - 3 * mu2 ** 2) / model.step, mu1, mu0


@pytest.fixture(scope="module")
def runs():
    """Ensembles shared by the statistical tests (about 6 s in all): key -> (model,
    result)."""
    out = {}
    for key, reading, dx, seed in (("strat", "stratonovich", 0.25, 11),
                                   ("strat_coarse", "stratonovich", 0.5, 12),
                                   ("ito", "ito", 0.25, 13)):
        m = ScalarContinuum(reading=reading, dx=dx, **BASE)
        out[key] = m, m.compute(200, rng=seed, observables={
            "response_mean": {"x0": 0.0, "force": 2.0}, "response_width": {},
            "weight_mean": {}})
    return out


def d_r(r):
    return r.variables["diffusion_renormalised"][1], \
        r.variables["diffusion_renormalised_stderr"][1]


# -- conservation and output shape -----------------------------------------------------------
def test_weight_conserved_exactly_and_response_normalised(runs):
    for m, r in runs.values():
        t = r.coords["depth"][1]
        wm = r.variables["weight_mean"][1]
        np.testing.assert_allclose(wm, m.rho * t, rtol=0, atol=1e-11 * t[-1])
        resp = r.variables["response_mean"][1]
        np.testing.assert_allclose(resp.sum(1) * m.dx, 2.0, rtol=1e-12)
        ds = make_dataset(variables=r.variables, coords=r.coords, attrs=r.attrs)
        assert ds["response_mean"].dims == ("depth", "x")
        assert ds["diffusion_renormalised"].dims == ()
        for name in ds.variables:
            assert ds[name].attrs["units"] == "1" and ds[name].attrs["long_name"]


def test_same_seed_same_result_and_x0_option():
    kw = dict(BASE, depth=4.0, n_depths=2, dx=0.5)
    a = ScalarContinuum(**kw).compute(3, rng=5, observables={"response_mean": {"x0": 10.2}})
    b = ScalarContinuum(**kw).compute(3, rng=5, observables={"response_mean": {"x0": 10.2}})
    c = ScalarContinuum(**kw).compute(3, rng=6, observables={"response_mean": {"x0": 10.2}})
    ra, rb, rc = (r.variables["response_mean"][1] for r in (a, b, c))
    assert np.array_equal(ra, rb) and not np.array_equal(ra, rc)
    x = a.coords["x"][1]
    assert a.variables["response_mean"][2]["x0"] == 10.0  # snapped to the cell centre
    assert abs((x * ra[-1]).sum() * kw["dx"] - 10.0) < 1.0


def test_models_are_frozen_and_compute_returns_its_results():
    """compute stores nothing on the model and returns a Result; dt is the step asked
    for (None: a quarter of the stability bound), step the one used."""
    m = ScalarContinuum(**dict(BASE, depth=2.0, n_depths=2, dx=0.5))
    before = dataclasses.asdict(m)
    r = m.compute(2, rng=1, observables=["weight_mean"])
    assert isinstance(r, Result) and dataclasses.asdict(m) == before
    assert m.dt is None and r.attrs["dt"] == m.step
    assert m.step <= 0.25 * m.stability_bound and m.step * m.steps_per_depth == 1.0
    p = ScalarPile(V0=1.0, c=2.0, height=2.0, dx=0.5)
    before = dataclasses.asdict(p)
    r = p.compute()
    assert isinstance(r, Result) and dataclasses.asdict(p) == before
    assert not hasattr(p, "variables") and not hasattr(p, "profile")
    assert p.half_width is None and r.attrs["half_width"] == p.grid_half_width
    for obj, name in ((m, "sigma"), (p, "V0")):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(obj, name, 0.1)


# -- exact mean of the schemes (cubature) --------------------------------------------------------
@pytest.mark.parametrize("reading", ["stratonovich", "ito"])
def test_scheme_mean_diffusion_is_the_stated_value(reading):
    for dx in (0.5, 0.25):
        m = ScalarContinuum(reading=reading, dx=dx, **BASE)
        _, D, _, mu1, mu0 = one_step_mean(m)
        assert abs(mu0 - 1) < 1e-12 and abs(mu1) < 1e-12
        assert abs(D - m.predicted_diffusion("scheme")) < 1e-12
    if reading == "ito":
        assert m.predicted_diffusion("scheme") == m.D0


def test_stratonovich_dx_convergence_is_second_order():
    """Error of the scheme's D_R against the continuum D0 + sigma^2 g(0)/2: predicted
    sigma^2 (g(0) - g(dx)) / 2 = sigma^2 dx^2 sum_m k_m^2 / (2 width) + O(dx^4)
    (-> sigma^2 g(0) (Lambda dx)^2 / 12 for an infinite box); measured order > 1.8, -> 2."""
    errs = []
    for dx in (0.5, 0.25, 0.125, 0.0625):
        m = ScalarContinuum(dx=dx, **BASE)
        errs.append(m.predicted_diffusion("continuum") - one_step_mean(m)[1])
        k = 2 * np.pi * np.arange(1, m.n_modes + 1) / m.width
        lead = m.sigma ** 2 * dx ** 2 * (k ** 2).sum() / (2 * m.width)
        # Relative size of the O(dx^4) term: (Lambda dx)^2 / 10 for a flat spectrum.
        assert errs[-1] > 0 and abs(errs[-1] / lead - 1) < 0.15 * (m.Lambda * dx) ** 2
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 1.8) and abs(orders[-1] - 2) < 0.02, orders


def test_stratonovich_dt_exact_for_D_and_first_order_in_fourth_cumulant():
    """D_R of the Heun scheme is independent of dt (to rounding); its fourth cumulant
    per unit depth approaches the semi-discrete value 2 D0 dx^2 + 4 s dx^2
    (s = sigma^2 g(dx)) with error -24 dt (D0 s/2 + s^2/8): weak order 1."""
    dx = 0.25
    Ds, errs = [], []
    for frac in (1.0, 0.5, 0.25, 0.125):
        m0 = ScalarContinuum(dx=dx, **BASE)
        bound = 0.5 * dx ** 2 / (m0.D0 + m0.sigma ** 2 * m0.g0)
        m = ScalarContinuum(dx=dx, dt=frac * bound, **BASE)
        _, D, k4, _, _ = one_step_mean(m)
        s = m.sigma ** 2 * m.g_dx
        limit = 2 * m.D0 * dx ** 2 + 4 * s * dx ** 2
        assert abs(k4 - limit + 24 * m.step * (m.D0 * s / 2 + s * s / 8)) < 1e-10
        Ds.append(D)
        errs.append(abs(k4 - limit))
    assert np.ptp(Ds) < 1e-12
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(orders - 1) < 0.05), orders


# -- Monte Carlo: the full stochastic pipeline -----------------------------------------------------
def test_stratonovich_gives_renormalised_diffusion(runs):
    m, r = runs["strat"]
    D, se = d_r(r)
    assert se > 0 and se < 0.03
    assert abs(D - m.predicted_diffusion("scheme")) < Z * se
    bias = m.predicted_diffusion("continuum") - m.predicted_diffusion("scheme")
    assert abs(D - m.predicted_diffusion("continuum")) < Z * se + bias
    # The finite box only changes g(0) by the mode count, 63/64 here.
    assert abs(m.predicted_diffusion("infinite") - m.predicted_diffusion("continuum")) < 0.01


def test_monte_carlo_sees_the_dx_error(runs):
    """At dx = l_x/2 the scheme's D_R is 0.11 below the continuum value: the ensemble
    agrees with the scheme, rejects the continuum value, and the change from dx = 0.5 to
    0.25 matches the predicted one."""
    (fine, rf), (coarse, rc) = runs["strat"], runs["strat_coarse"]
    Dc, sec = d_r(rc)
    Df, sef = d_r(rf)
    assert abs(Dc - coarse.predicted_diffusion("scheme")) < Z * sec
    assert coarse.predicted_diffusion("continuum") - Dc > Z * sec
    pred = fine.predicted_diffusion("scheme") - coarse.predicted_diffusion("scheme")
    assert abs((Df - Dc) - pred) < Z * math.hypot(sef, sec)


def test_ito_keeps_bare_diffusion_and_rejects_stratonovich(runs):
    m, r = runs["ito"]
    D, se = d_r(r)
    assert abs(D - m.D0) < Z * se
    strat = ScalarContinuum(reading="stratonovich", dx=m.dx, **BASE)
    assert abs(D - strat.predicted_diffusion("continuum")) > Z * se  # negative control


def test_stratonovich_rejects_ito_and_the_notes_literal_coefficient(runs):
    m, r = runs["strat"]
    D, se = d_r(r)
    assert D - m.D0 > Z * se
    assert m.predicted_diffusion("notes") - D > Z * se  # sigma^2 Lambda / 2 is pi x too big


def test_width_grows_linearly(runs):
    """Variance of the averaged response vs depth: each depth within Z standard errors
    of 2 D t with the fitted D."""
    for _, r in runs.values():
        D, _ = d_r(r)
        t = r.coords["depth"][1][1:]
        wdt = r.variables["response_width"][1][1:]
        se = r.variables["response_width_stderr"][1][1:]
        assert np.all(np.abs(wdt - 2 * D * t) < Z * se + 1e-9)


# -- the biased pile ------------------------------------------------------------------------------
PILE = dict(V0=1.0, c=2.0, height=10.0, rho=1.0)


def test_pile_analytic_solution_is_consistent():
    t = PILE["height"]
    x = np.linspace(-25, 25, 200001)
    w = pile_profile_analytic(x, t, PILE["V0"], PILE["c"])
    assert abs(np.trapezoid(w, x) - PILE["rho"] * PILE["c"] * t ** 2) < 1e-6
    assert pile_profile_analytic(0.0, t, 1.0, 2.0) == 0.0
    assert abs(pile_profile_analytic(t * 1.0, t, 1.0, 2.0) - t) < 1e-12  # continuous
    assert pile_profile_analytic(20.0, t, 1.0, 2.0) == 0.0


def test_pile_D0_zero_matches_piecewise_linear_solution():
    """Max error (at the peak kinks x = +-V0 t, which the TVD limiter clips) shrinks at a
    measured order 0.66; the L1 error at order ~1.4.  Bands: max order > 0.5, L1 > 1."""
    emax, el1 = [], []
    for dx in (0.2, 0.1, 0.05, 0.025):
        p = ScalarPile(D0=0.0, dx=dx, **PILE)
        r = p.compute(("profile", "profile_analytic", "total_weight"))
        e = r.variables["profile"][1] - r.variables["profile_analytic"][1]
        emax.append(np.abs(e).max())
        el1.append(np.abs(e).sum() * dx)
        assert abs(r.variables["total_weight"][1] / p.pile_weight - 1) < 1e-13
    omax = np.log2(np.array(emax[:-1]) / np.array(emax[1:]))
    ol1 = np.log2(np.array(el1[:-1]) / np.array(el1[1:]))
    assert np.all(omax > 0.5) and np.all(ol1 > 1.0), (omax, ol1)
    assert emax[-1] < 0.01 * r.variables["profile"][1].max()


@pytest.mark.parametrize("D0", [0.0, 0.1, 1.0])
def test_pile_dip_and_total_weight(D0):
    p = ScalarPile(D0=D0, dx=0.05, **PILE)
    r = p.compute(("profile", "total_weight"))
    w, x = r.variables["profile"][1], r.coords["x"][1]
    centre = np.interp(0.0, x, w)
    assert centre < 0.2 * w.max()
    assert abs(x[np.argmax(w)]) > 5.0  # maxima near +-V0 t = +-10
    assert abs(r.variables["total_weight"][1] / p.pile_weight - 1) < 1e-12
    np.testing.assert_allclose(w, w[::-1], rtol=0, atol=1e-12 * w.max())


def test_pile_without_bias_has_no_dip():
    r = ScalarPile(V0=0.0, c=2.0, height=10.0, dx=0.05).compute()
    w, x = r.variables["profile"][1], r.coords["x"][1]
    assert np.interp(0.0, x, w) > 0.99 * w.max()


def test_pile_small_D0_approaches_D0_zero():
    prof = {}
    for D0 in (0.0, 1e-3, 1e-2):
        prof[D0] = ScalarPile(D0=D0, dx=0.05, half_width=25.0, **PILE).compute(
        ).variables["profile"][1]
    d1 = np.abs(prof[1e-3] - prof[0.0]).max()
    d2 = np.abs(prof[1e-2] - prof[0.0]).max()
    assert d1 < d2 < 1.0


# -- validation -----------------------------------------------------------------------------------
@pytest.mark.parametrize("kw, name", [
    (dict(D0=-1), "D0"), (dict(sigma=-0.1), "sigma"), (dict(reading="midpoint"), "reading"),
    (dict(width=0), "width"), (dict(depth=-1), "depth"), (dict(dx=0), "dx"),
    (dict(correlation_length=0), "correlation_length"),
    (dict(correlation_length=0.2), "correlation_length"), (dict(dt=-1), "dt"),
    (dict(dt=1.0), "dt"), (dict(rho=-1), "rho"), (dict(n_depths=0), "n_depths"),
    (dict(dx=0.3), "dx"), (dict(reading="ito", D0=0.1, sigma=1.0), "D0"),
])
def test_continuum_bad_parameters(kw, name):
    with pytest.raises(FieldError) as e:
        ScalarContinuum(**{**dict(width=16.0, depth=2.0, dx=0.25), **kw})
    assert e.value.field == name and str(e.value).startswith(f"{name}: ")


@pytest.mark.parametrize("samples, observables, path", [
    (0, None, "samples"), (-1, None, "samples"), (1.5, None, "samples"),
    (True, None, "samples"),
    (1, {"stress": {}}, "observables.stress"),
    (1, {"response_mean": {"force": 0}}, "observables.response_mean.force"),
    (1, {"response_mean": {"fit_start": 0.5}}, "observables.response_mean.fit_start"),
    (1, {"response_width": {"fit_start": 1.0}}, "observables.response_width.fit_start"),
    (1, {"response_width": {"fit_start": 0.5},
         "diffusion_renormalised": {"fit_start": 0.25}},
     "observables.diffusion_renormalised.fit_start"),
    (1, {"response_mean": {"x0": 1.0}, "response_width": {"x0": 2.0}},
     "observables.response_width.x0"),
    (1, {"weight_mean": {"x0": 1.0}}, "observables.weight_mean.x0"),
])
def test_continuum_bad_compute_arguments(samples, observables, path):
    m = ScalarContinuum(width=16.0, depth=1.0, dx=0.5, n_depths=1)
    with pytest.raises(FieldError) as e:
        m.compute(samples, rng=1, **({} if observables is None else
                                     {"observables": observables}))
    assert e.value.field == path


@pytest.mark.parametrize("kw, name", [
    (dict(V0=-1), "V0"), (dict(V0=2.0), "V0"), (dict(c=0), "c"), (dict(D0=-0.1), "D0"),
    (dict(height=0), "height"), (dict(dx=-0.1), "dx"), (dict(rho=0), "rho"),
    (dict(half_width=5.0), "half_width"), (dict(cfl=2.0), "cfl"),
])
def test_pile_bad_parameters(kw, name):
    with pytest.raises(FieldError) as e:
        ScalarPile(**{**dict(V0=1.0, c=2.0), **kw})
    assert e.value.field == name and str(e.value).startswith(f"{name}: ")


def test_pile_bad_observables():
    p = ScalarPile(V0=1.0, c=2.0, height=2.0, dx=0.5)
    for observables, path in ((("profile", "dip"), "observables.dip"),
                              ({"profile": {"x0": 1.0}}, "observables.profile.x0"),
                              ((), "observables")):
        with pytest.raises(FieldError) as e:
            p.compute(observables)
        assert e.value.field == path
