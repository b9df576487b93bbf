"""Tests of the discrete scalar q-model (glassgrain/statics/qmodel.py).

* the numba kernel and its driver against a plain NumPy row-by-row reference written
  from eq. (liudiscret) in its *gather* form (the kernel scatters), fed the same q's;
* transmission-law samplers against their marginal densities (KS), rows summing to one;
* physics of the notes ("The Scalar Model I"): <w> = depth w0 exactly; the flat law's
  Gamma(N) weight distribution; the truncated law's stretched tail; the Takayasu
  exponents; the un-averaged response ("The Scalar Model II");
* validation: every bad parameter or option is a FieldError naming its path (the
  parameter, or observables.<name>.<option>); the model is frozen and compute returns
  its results without storing them on it.

Statistical tests use fixed seeds and bounds for an overall false-alarm probability of
about 1e-3 per test (Bonferroni over the comparisons inside a test). Exponent fits are
compared with bands whose width is stated beside each test: they are set by finite depth
and fit range (systematic), measured on this lattice, not by the statistical error alone.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import integrate, stats
from scipy.optimize import curve_fit

from glassgrain import rng as grng
from glassgrain.errors import FieldError
from glassgrain.output import Result, make_dataset
from glassgrain.statics import qmodel as Q
from glassgrain.statics.qmodel import (Dirichlet, Flat, Power, QModel, Takayasu,
                                       Truncated, make_law)

P_FALSE = 1e-3


def z_bound(m, p=P_FALSE):
    return stats.norm.isf(p / (2.0 * m))


def loglog_slope(x, y):
    return np.polyfit(np.log(x), np.log(y), 1)[0]


# -- naive reference ----------------------------------------------------------------------

def shifts(dimension, N):
    """(axis, shift) of each law component's target: component k of grain s lands on
    s + shift along axis (the module docstring's lattices)."""
    if dimension == 1:
        return [(0, -1), (0, 1)] if N == 2 else [(0, -1), (0, 0), (0, 1)]
    return [(0, -1), (0, 1), (1, -1), (1, 1)]


def naive(dimension, N, w0, W, H, qrows, overload=None):
    """Plain NumPy, row by row, gather form of eq. (liudiscret):
    w(s, j) = w0 + sum_k q_k(s - shift_k, j - 1) w(s - shift_k, j - 1).

    qrows : (H, N, *shape) fractions of the grains of rows 0..H-1 (row 0 = surface).
    overload : (x0, depth0, force) or None.
    Returns (w, g): (H, *shape) weights and responses of depths 1..H.
    """
    shape = (W,) * dimension
    sh = shifts(dimension, N)
    w = np.zeros(shape)
    g = np.zeros(shape)
    if overload is not None and overload[1] == 0:
        g[(overload[0],) * dimension] = overload[2]
    ws, gs = [], []
    for R in range(H):
        q = qrows[R]
        new = np.full(shape, w0)
        gnew = np.zeros(shape)
        for k, (ax, d) in enumerate(sh):
            new += np.roll(q[k] * w, d, axis=ax)
            gnew += np.roll(q[k] * g, d, axis=ax)
        if overload is not None:
            if R + 1 == overload[1]:
                gnew = np.zeros(shape)
                gnew[(overload[0],) * dimension] = overload[2]
            elif R + 1 < overload[1]:
                gnew = np.zeros(shape)
        w, g = new, gnew
        ws.append(w)
        gs.append(g)
    return np.array(ws), np.array(gs)


@dataclasses.dataclass(frozen=True, eq=False)
class Replay(Q.Flat):
    """A 'law' that hands the driver prescribed fractions, in the order it asks for
    them: per sample, an (N, sites * H) array, consumed row block by row block. A Flat
    subclass only so that QModel's law declaration (the laws a scene may name) admits
    it; its cursor (sample, position) is the one mutable part, as a replay's must be."""

    qs: tuple = ()
    cursor: list = dataclasses.field(default_factory=lambda: [-1, 0])

    def _draw(self, rng, n, N):
        sample, pos = self.cursor
        if sample < 0 or pos >= self.qs[sample].shape[1]:
            sample, pos = sample + 1, 0
        self.cursor[:] = [sample, pos + n]
        return np.ascontiguousarray(self.qs[sample][:, pos:pos + n])


def replay(qs):
    """A Replay of per-sample (N, H, sites) fraction arrays."""
    return Replay(tuple(q.reshape(q.shape[0], -1) for q in qs))


LATTICES = [(1, 2), (1, 3), (2, 4)]


@pytest.mark.parametrize("dimension,N", LATTICES)
def test_kernel_matches_naive_reference(dimension, N):
    W, H, samples, w0 = (12, 9, 3, 0.7) if dimension == 1 else (6, 7, 2, 1.3)
    rng = np.random.default_rng(11)
    S = W ** dimension
    qs = [Flat().sample(rng, H * S, N).T.reshape(N, H, S) for _ in range(samples)]
    overload = (W // 2 - 1, 2, 2.5)
    obs = {"weights": {"count": samples}, "response_sample": {"count": samples,
                                                              "x0": overload[0]},
           "response_mean": {"depth0": overload[1], "force": overload[2]},
           "weight_mean": {}, "weight_moment": {"orders": [2, 3, 0.5]},
           "weight_pdf": {"depths": [3, H], "bins": 7, "range": [0.2, 2.0]},
           "weight_correlation": {"depths": [1, 4, H]},
           "centroid_var": {}, "participation": {}}
    m = QModel(dimension, N, law=replay(qs), w0=w0, width=W, depth=H)
    V = {k: v[1] for k, v in m.compute(samples, rng=0, observables=obs).variables.items()}
    shape = (W,) * dimension
    ref = [naive(dimension, N, w0, W, H, q.reshape((N, H) + shape).swapaxes(0, 1),
                 overload) for q in qs]
    w = np.array([r[0] for r in ref])
    g = np.array([r[1] for r in ref])
    close = dict(rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(V["weights"], w, **close)
    np.testing.assert_allclose(V["response_sample"], g, **close)
    axes = tuple(range(2, 2 + dimension))
    np.testing.assert_allclose(V["weight_mean"], w.mean(axis=(0,) + axes), **close)
    for o, n in enumerate([2, 3, 0.5]):
        np.testing.assert_allclose(V["weight_moment"][:, o],
                                   (w ** n).mean(axis=(0,) + axes), **close)
    np.testing.assert_allclose(V["response_mean"], g.mean(axis=0), **close)
    np.testing.assert_allclose(V["response_var"], g.var(axis=0, ddof=1), atol=1e-12)
    for k, d in enumerate([3, H]):
        u = w[:, d - 1].ravel() / (d * w0)
        counts, _ = np.histogram(u, bins=7, range=(0.2, 2.0))
        np.testing.assert_allclose(V["weight_pdf"][k], counts / (u.size * (1.8 / 7)),
                                   **close)
        assert V["weight_pdf_below"][k] == np.mean(u < 0.2)
        assert V["weight_pdf_above"][k] == np.mean(u >= 2.0)
    for k, d in enumerate([1, 4, H]):
        f = w[:, d - 1]
        corr = np.zeros(shape)
        for idx in np.ndindex(*shape):
            sh = tuple(-i for i in idx)
            corr[idx] = np.mean(f * np.roll(f, sh, axis=tuple(range(1, 1 + dimension))))
        np.testing.assert_allclose(V["weight_correlation"][k], corr / (d * w0) ** 2 - 1,
                                   **close)
    # centroid and participation of each sample's response, minimum-image displacement
    disp = (np.arange(W) - overload[0] + (W - 1) // 2) % W - (W - 1) // 2
    grids = np.meshgrid(*([disp] * dimension), indexing="ij")
    c2 = np.full((samples, H), np.nan)
    y2 = np.full((samples, H), np.nan)
    for s in range(samples):
        for j in range(overload[1] - 1, H):
            G = g[s, j]
            c2[s, j] = sum((np.sum(G * x) / G.sum()) ** 2 for x in grids)
            y2[s, j] = np.sum(G ** 2) / G.sum() ** 2
    live = np.arange(1, H + 1) >= overload[1]
    np.testing.assert_allclose(V["centroid_var"][live], c2.mean(0)[live], **close)
    np.testing.assert_allclose(V["participation"][live], y2.mean(0)[live], **close)
    assert np.all(np.isnan(V["centroid_var"][~live]))


def test_surface_overload_and_compact_q():
    """depth0 = 0 (overload on the surface, spread by the surface row's q's) and the
    N = 2 compact draw (q_- only; the kernel's fast path) against the reference."""
    W, H = 10, 6
    rng = np.random.default_rng(3)
    q = rng.random((1, H, W))
    m = QModel(law=replay([q]), width=W, depth=H)
    r = m.compute(1, observables={"weights": {}, "response_sample": {"x0": 3}})
    full = np.concatenate([q, 1.0 - q]).swapaxes(0, 1)
    w, g = naive(1, 2, 1.0, W, H, full, (3, 0, 1.0))
    np.testing.assert_allclose(r.variables["weights"][1][0], w, rtol=1e-13)
    np.testing.assert_allclose(r.variables["response_sample"][1][0], g, rtol=1e-13)


def test_samples_are_reproducible_alone():
    """SPEC 7: sample s uses child_generator(root, s); the first samples of a longer run
    are the samples of a shorter one, and sample 2 can be rebuilt from its generator."""
    law = Dirichlet(0.7)
    obs = {"weights": {"count": 3}}
    a = QModel(law=law, width=16, depth=20).compute(3, rng=42, observables=obs)
    b = QModel(law=law, width=16, depth=20).compute(5, rng=42, observables=obs)
    np.testing.assert_array_equal(a.variables["weights"][1], b.variables["weights"][1])
    m = QModel(law=law, width=16, depth=20)
    gen = grng.child_generator(grng.root_sequence(42), 2)
    q = np.concatenate([law._draw(gen, m.block_rows * 16, 2)
                        for _ in range(0, 20, m.block_rows)], axis=1)[:, :20 * 16]
    q = np.concatenate([q, 1 - q]).reshape(2, 20, 16).swapaxes(0, 1)
    w, _ = naive(1, 2, 1.0, 16, 20, q)
    np.testing.assert_allclose(a.variables["weights"][1][2], w, rtol=1e-13)
    assert a.attrs["seed_entropy"] == "42"


# -- samplers -----------------------------------------------------------------------------

def numeric_cdf(density, lo, hi, n=20001):
    x = np.linspace(lo, hi, n)
    f = density(x)
    c = integrate.cumulative_trapezoid(f, x, initial=0.0)
    return lambda q: np.interp(q, x, c / c[-1]), c[-1]


SAMPLERS = [
    (Flat(), 2), (Flat(), 3), (Flat(), 4),
    (Dirichlet(0.5), 3), (Dirichlet(2.5), 2), (Dirichlet(0.01), 2), (Dirichlet(0.02), 3),
    (Power(0.3), 2), (Power(2.0), 4),
    (Truncated(0.7), 2), (Truncated(0.45), 3), (Truncated(0.6), 3), (Truncated(0.8), 3),
    (Truncated(0.3), 4), (Truncated(0.45), 4), (Truncated(0.7), 4),
]


@pytest.mark.parametrize("law,N", SAMPLERS, ids=lambda v: repr(v))
def test_sampler_against_density(law, N):
    """Every component (the N = 2 and N = 3 fast paths leave the last one implicit) has
    the marginal density: KS test, Bonferroni over the N components. Flat N = 2 is
    uniform, Dirichlet/Power marginals are Beta(a, (N - 1) a), Truncated is compared with
    its conditional density integrated numerically."""
    rng = np.random.default_rng(2024)
    q = law.sample(rng, 20000, N)
    assert q.shape == (20000, N) and q.dtype == np.float64
    np.testing.assert_allclose(q.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    assert np.all(q >= -1e-15)
    if isinstance(law, (Dirichlet, Power)):
        a = law.alpha if isinstance(law, Dirichlet) else law.gamma
        B = stats.beta(a, (N - 1) * a)
        # 1 - sf above 1/2: the cdf itself loses all precision next to q = 1, where
        # small alphas put much of their mass
        cdf = lambda x: np.where(x < 0.5, B.cdf(x), 1.0 - B.sf(x))  # noqa: E731
    elif isinstance(law, Truncated):
        assert np.all(q <= law.q_max + 1e-12)
        cdf, total = numeric_cdf(lambda x: law.density(x, N), 0.0, law.q_max)
        assert abs(total - 1.0) < 1e-4          # the density is normalised
    else:
        cdf = stats.beta(1, N - 1).cdf
        if N == 2:
            np.testing.assert_allclose(law.density([0.1, 0.9], 2), 1.0)
    tiny = isinstance(law, Dirichlet) and law.alpha < 0.05
    # N = 2 keeps q_1 only; q_2 = 1 - q_1 is rounded to 0 when q_1 rounds to 1, so for
    # the tiny-alpha law only the explicit component resolves q's below 1e-16
    for k in range(1 if tiny and N == 2 else N):
        x = q[:, k]
        if tiny:
            # Much of the mass lies within 1e-16 of q = 1, where doubles tie at 1.0 and
            # KS (continuous laws, no ties) does not apply: test the resolved half
            # q < 1/2 against the conditional cdf, and its weight by a binomial z-test.
            half = float(cdf(0.5))
            low = x[x < 0.5]
            zh = (low.size - x.size * half) / math.sqrt(x.size * half * (1 - half))
            assert abs(zh) < z_bound(2 * N)
            assert stats.kstest(low, lambda v: cdf(v) / half).pvalue > P_FALSE / (2 * N)
        else:
            assert stats.kstest(x, cdf).pvalue > P_FALSE / N


def test_flat_equals_dirichlet_one_in_law():
    rng = np.random.default_rng(5)
    a = Flat().sample(rng, 20000, 3)[:, 0]
    b = Dirichlet(1.0).sample(rng, 20000, 3)[:, 0]
    assert stats.ks_2samp(a, b).pvalue > P_FALSE
    np.testing.assert_allclose(Power(1.3).density(np.r_[0.2, 0.5], 3),
                               Dirichlet(1.3).density(np.r_[0.2, 0.5], 3))


@pytest.mark.parametrize("N", [2, 3, 4])
def test_takayasu_sampler(N):
    rng = np.random.default_rng(9)
    q = Takayasu().sample(rng, 30000, N)
    assert set(np.unique(q)) == {0.0, 1.0}
    np.testing.assert_array_equal(q.sum(axis=1), 1.0)
    counts = q.sum(axis=0)
    assert stats.chisquare(counts).pvalue > P_FALSE
    with pytest.raises(ValueError, match="no density"):
        Takayasu().density(0.5)


@pytest.mark.parametrize("N,c", [(3, 0.4), (3, 0.55), (3, 0.62), (3, 0.9), (4, 0.3),
                                 (4, 0.4), (4, 0.6)])
def test_truncated_acceptance(N, c):
    """The cap fraction A_N(c) of the flat simplex (inclusion-exclusion) against Monte
    Carlo, and the sampler's acceptance, which the mixed method keeps >= 1/2 for N <= 4
    (rejection from the flat law alone would accept 4 % at N = 3, c = 0.4)."""
    rng = np.random.default_rng(4)
    p = Flat().sample(rng, 200000, N)
    frac = np.mean(p.max(axis=1) <= c)
    a = float(Q._cap_fraction(N, c))
    assert abs(frac - a) < z_bound(1) * math.sqrt(a * (1 - a) / p.shape[0]) + 1e-12
    assert Truncated(c).acceptance(N) >= 0.5


# -- validation -----------------------------------------------------------------------------

@pytest.mark.parametrize("make,param", [
    (lambda: Dirichlet(0), "alpha"), (lambda: Dirichlet(-1), "alpha"),
    (lambda: Dirichlet(float("nan")), "alpha"), (lambda: Power(0), "gamma"),
    (lambda: Truncated(0), "q_max"), (lambda: Truncated(1.2), "q_max"),
    (lambda: Truncated(0.5).sample(np.random.default_rng(), 3, 2), "q_max"),
    (lambda: QModel(law=Truncated(0.3), neighbours=3), "law.q_max"),
    (lambda: make_law("gauss"), "name"), (lambda: make_law("flat", alpha=1), "alpha"),
    (lambda: make_law("dirichlet", alpha=0), "alpha"),
    (lambda: Flat().sample(np.random.default_rng(), 3, 1), "N"),
    (lambda: QModel(dimension=3), "dimension"), (lambda: QModel(neighbours=4), "neighbours"),
    (lambda: QModel(dimension=2, neighbours=2), "neighbours"),
    (lambda: QModel(width=-4), "width"), (lambda: QModel(width=2.5), "width"),
    (lambda: QModel(depth=0), "depth"), (lambda: QModel(w0=0), "w0"),
    (lambda: QModel(law="flat"), "law"), (lambda: QModel(dimension=True), "dimension"),
])
def test_bad_parameters_name_themselves(make, param):
    with pytest.raises(FieldError) as e:
        make()
    assert e.value.field == param
    assert str(e.value).startswith(f"{param}: ")


def test_model_is_frozen_and_compute_returns_its_results():
    """compute stores nothing on the model (it is a frozen dataclass of its parameters)
    and returns a Result; two computes of one model give the same numbers."""
    m = QModel(law=Dirichlet(0.5), width=16, depth=12)
    before = dataclasses.asdict(m)
    a = m.compute(2, rng=3, observables={"weight_moment": {}})
    b = m.compute(2, rng=3, observables={"weight_moment": {}})
    assert isinstance(a, Result) and dataclasses.asdict(m) == before
    assert not hasattr(m, "variables")
    np.testing.assert_array_equal(a.variables["weight_moment"][1],
                                  b.variables["weight_moment"][1])
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.width = 32
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.law.alpha = 1.0


def test_make_law():
    assert make_law("flat") == Flat()
    assert make_law("dirichlet", alpha=0.5) == Dirichlet(0.5)
    assert make_law("takayasu") == Takayasu()
    assert make_law("truncated", q_max=0.7) == Truncated(0.7)
    assert make_law("power", gamma=2) == Power(2)


@pytest.mark.parametrize("obs,path", [
    ({"stress": {}}, "observables.stress"),
    ({"weight_pdf": {"bins": 10}}, "observables.weight_pdf.depths"),
    ({"weight_pdf": {"depths": [0]}}, "observables.weight_pdf.depths[0]"),
    ({"weight_pdf": {"depths": [5, 11]}}, "observables.weight_pdf.depths[1]"),
    ({"weight_pdf": {"depths": [5, 5]}}, "observables.weight_pdf.depths"),
    ({"weight_pdf": {"depths": [5], "bins": 0}}, "observables.weight_pdf.bins"),
    ({"weight_pdf": {"depths": [5], "range": [2, 1]}}, "observables.weight_pdf.range[1]"),
    ({"weight_pdf": {"depths": [5], "range": [0, 1], "spacing": "log"}},
     "observables.weight_pdf.range[0]"),
    ({"weight_pdf": {"depths": [5], "spacing": "cubic"}}, "observables.weight_pdf.spacing"),
    ({"weight_pdf": {"depths": [5], "colour": 1}}, "observables.weight_pdf.colour"),
    ({"weight_pdf": {"depths": [5], "stride": 9}}, "observables.weight_pdf.stride"),
    ({"weight_moment": {"orders": []}}, "observables.weight_moment.orders"),
    ({"weight_mean": {"bins": 3}}, "observables.weight_mean.bins"),
    ({"response_mean": {"x0": 99}}, "observables.response_mean.x0"),
    ({"response_mean": {"depth0": 20}}, "observables.response_mean.depth0"),
    ({"response_mean": {"x0": 1}, "centroid_var": {"x0": 2}},
     "observables.centroid_var.x0"),
    ({"response_sample": {"count": 0}}, "observables.response_sample.count"),
    ({"weights": {"count": 2}, "response_sample": {"count": 3}},
     "observables.response_sample.count"),
    ({"weight_correlation": {}}, "observables.weight_correlation.depths"),
    ({}, "observables"),
])
def test_bad_observables_name_the_option(obs, path):
    with pytest.raises(FieldError) as e:
        QModel(width=8, depth=10).compute(1, rng=0, observables=obs)
    assert e.value.field == path
    with pytest.raises(FieldError) as e:
        QModel(width=8, depth=10).compute(0, rng=0, observables={"weight_mean": {}})
    assert e.value.field == "samples"


def test_shared_options_serve_every_observable():
    """An overload option given to one response observable is the overload of all (one
    per compute), and weights / response_sample keep one count (one sample dimension)."""
    r = QModel(width=8, depth=10).compute(
        3, rng=0, observables={"response_mean": {}, "centroid_var": {"x0": 2, "force": 3.0},
                               "response_sample": {}, "weights": {"count": 2}})
    for name in ("response_mean", "centroid_var", "response_sample"):
        assert r.variables[name][2]["x0"] == 2 and r.variables[name][2]["force"] == 3.0
    kept = {r.variables[name][1].shape[0] for name in ("response_sample", "weights")}
    assert kept == {2}
    np.testing.assert_allclose(r.variables["response_mean"][1].sum(axis=1), 3.0)


def test_outputs_build_a_dataset():
    calls = []
    m = QModel(width=16, depth=12).compute(
        3, rng=1, progress=lambda i, n: calls.append((i, n)),
        observables={"weight_mean": {}, "weight_pdf": {"depths": [4, 12]},
                     "response_mean": {}, "centroid_var": {},
                     "weight_correlation": {"depths": [12]}, "weights": {"count": 2}})
    ds = make_dataset(variables=m.variables, coords=m.coords, attrs=m.attrs)
    assert calls == [(1, 3), (2, 3), (3, 3)]
    assert ds["weight_pdf"].dims == ("pdf_depth", "w_bin")
    assert ds["weights"].dims == ("sample", "depth", "x")
    bounds = {v.attrs["bounds"] for v in ds.variables.values() if "bounds" in v.attrs}
    assert bounds == {"w_bin_bounds"}
    for name, v in ds.variables.items():
        if name in bounds:
            assert not v.attrs, name         # CF 7.1: it takes its coordinate's attributes
        else:
            assert v.attrs["units"] == "1" and v.attrs["long_name"], name
    m2 = QModel(dimension=2, neighbours=4, width=6, depth=5).compute(
        2, rng=1, observables={"response_mean": {}, "weight_correlation": {"depths": [5]}})
    ds2 = make_dataset(variables=m2.variables, coords=m2.coords, attrs=m2.attrs)
    assert ds2["response_mean"].dims == ("depth", "x", "y")


# -- physics ---------------------------------------------------------------------------------

LAWS = [Flat(), Dirichlet(0.3), Takayasu(), Truncated(0.7), Power(2.0)]


@pytest.mark.parametrize("dimension,N", LATTICES)
@pytest.mark.parametrize("law", LAWS, ids=repr)
def test_mean_weight_is_depth_times_w0(law, dimension, N):
    """Each grain passes on all its weight, so a row carries exactly depth * w0 per site
    (sum over the row, for any q's); only rounding separates the mean from it."""
    if isinstance(law, Truncated) and N == 4:
        law = Truncated(0.4)
    W = 64 if dimension == 1 else 8
    r = QModel(dimension, N, law=law, w0=0.8, width=W, depth=60).compute(
        3, rng=8, observables={"weight_mean": {}})
    np.testing.assert_allclose(r.variables["weight_mean"][1], 0.8 * np.arange(1, 61),
                               rtol=1e-12)


def gamma_chi2(m, shape):
    """Chi-square p-value of the single weight_pdf depth of ``m`` against
    Gamma(shape, scale 1/shape), the counts below/above the range included, bins
    merged from the top until every expected count is >= 5."""
    V = m.variables
    total = V["weight_pdf"][2]["count"]
    b = m.coords["w_bin_bounds"][1]
    edges = np.r_[b[:, 0], b[-1, 1]]
    counts = np.r_[V["weight_pdf_below"][1][0],
                   V["weight_pdf"][1][0] * np.diff(edges),
                   V["weight_pdf_above"][1][0]] * total
    counts = np.rint(counts)
    cdf = stats.gamma.cdf(edges, shape, scale=1.0 / shape)
    expected = np.diff(np.r_[0.0, cdf, 1.0]) * total
    obs_m, exp_m = [], []
    o = e = 0.0
    for ci, ei in zip(counts, expected):
        o += ci
        e += ei
        if e >= 5:
            obs_m.append(o)
            exp_m.append(e)
            o = e = 0.0
    obs_m[-1] += o
    exp_m[-1] += e
    obs_m, exp_m = np.array(obs_m), np.array(exp_m)
    chi2 = np.sum((obs_m - exp_m) ** 2 / exp_m)
    return stats.chi2.sf(chi2, obs_m.size - 1)


@pytest.mark.parametrize("N,depth", [(2, 2000), (3, 1000)])
def test_flat_weights_are_gamma_distributed(N, depth):
    """Flat law at large depth: u = w / <w> ~ Gamma(N, scale 1/N) (eq. (exptail)).

    Sample size: 32 sites per sample (stride 16 on width 512). The weights of a row are
    anticorrelated (sum rule: the row total is fixed, so sum_x C(x) = 0, spread over
    ~sqrt(depth) sites); measured C(16) ~ -0.01 against C(0) = Var u ~ 0.5, so the sites
    are nearly independent, and anticorrelation only narrows the count fluctuations
    (conservative chi-square).
    Finite depth: the one-site law approaches Gamma(N) as depth^(-1/2) (measured
    Var u = 1/N - a_N / sqrt(depth), a_2 ~ 1.05, a_3 ~ 0.45), so the sample size is kept
    where that bias is below the chi-square's resolution (non-centrality ~ 2 at these
    sizes). The negative control, Gamma(N + 1) on the same counts, must be rejected.
    """
    samples = 250
    m = QModel(neighbours=N, width=512, depth=depth).compute(
        samples, rng=100 + N,
        observables={"weight_pdf": {"depths": [depth], "bins": 40, "range": [0, 5],
                                    "stride": 16}})
    assert m.variables["weight_pdf"][2]["count"] == 32 * samples
    assert gamma_chi2(m, N) > P_FALSE
    assert gamma_chi2(m, N + 1) < P_FALSE


def stretched_fit(m):
    """beta (and its standard error) of a fit of log p(u) = A + c log u - a u^beta to the
    tail u >= 1 of the single weight_pdf depth, bins with >= 20 counts, weights from the
    Poisson error of each bin."""
    p = m.variables["weight_pdf"][1][0]
    u = m.coords["w_bin"][1]
    width = np.diff(m.coords["w_bin_bounds"][1], axis=1)[:, 0]
    n = p * m.variables["weight_pdf"][2]["count"] * width
    sel = (u >= 1.0) & (n >= 20)
    f = lambda u, A, c, a, b: A + c * np.log(u) - a * u ** b  # noqa: E731
    P, C = curve_fit(f, u[sel], np.log(p[sel]), p0=[1.0, 1.0, 2.0, 1.0],
                     sigma=1.0 / np.sqrt(n[sel]), maxfev=20000)
    return P[3], math.sqrt(C[3, 3])


def test_truncated_tail_is_stretched_exponential():
    """Truncated law, N = 2, q_max = 0.8: log P*(w) ~ -u^beta, beta = log 2 / log 1.6
    = 1.475 (faster than exponential).

    The fit range is pre-asymptotic (u from 1 to ~2.6, where log p falls by ~10) and
    depth 400 is not stationary (corrections ~ depth^(-1/2)): the same fit on the flat
    law (beta = 1) returns 1.17-1.25 over seeds, a systematic +0.2 that the truncated
    fit shares (raw 1.62-1.70 over seeds). Bands: raw beta within +-0.4 of the
    prediction; calibrated by the flat control, beta_trunc - (beta_flat - 1) within
    +-0.3 (measured 1.455-1.47 over three seeds; statistical error ~0.13, so 2.4
    sigma); and the truncated tail faster than the flat one by > 0.2.
    """
    obs = {"weight_pdf": {"depths": [400], "bins": 300, "range": [0, 12]}}
    bt, st = stretched_fit(QModel(law=Truncated(0.8), width=4096, depth=400)
                           .compute(100, rng=3, observables=obs))
    bf, sf = stretched_fit(QModel(law=Flat(), width=4096, depth=400)
                           .compute(100, rng=4, observables=obs))
    theory = math.log(2) / math.log(1.6)
    assert abs(bt - theory) < 0.4, (bt, st)
    assert abs(bf - 1.0) < 0.4, (bf, sf)
    assert abs(bt - (bf - 1.0) - theory) < 0.3, (bt, bf)
    assert bt - bf > 0.2, (bt, bf)


def test_takayasu_moment_and_power_law():
    """Takayasu law in 1+1 (notes, "The `critical' case"): <w^2> ~ depth^(5/2) and
    P(w) ~ w^-(1 + mu), mu = 1/3.

    <w^2>: log-log slope over depths 64..1024; measured 2.49-2.50 for depth ranges from
    16..128 up to 128..1024 (the approach to scaling is fast); band +-0.06.
    mu: log-binned density at depth 1024 fitted on 30 <= w <= 3000, between the
    discreteness of small (integer) weights and the cut-off ~ depth^(3/2) = 3.3e4;
    measured 0.32-0.34 over fit ranges; band +-0.05.
    """
    D = 1024
    m = QModel(law=Takayasu(), width=4096, depth=D).compute(
        20, rng=3, observables={"weight_moment": {"orders": [2]},
                                "weight_pdf": {"depths": [D], "bins": 60,
                                               "range": [1 / D, 100], "spacing": "log"}})
    d = m.coords["depth"][1]
    m2 = m.variables["weight_moment"][1][:, 0]
    sel = d >= 64
    assert abs(loglog_slope(d[sel], m2[sel]) - 2.5) < 0.06
    p = m.variables["weight_pdf"][1][0]
    w = m.coords["w_bin"][1] * D
    sel = (w >= 30) & (w <= 3000)
    assert np.all(p[sel] > 0)
    mu = -loglog_slope(w[sel], p[sel]) - 1.0
    assert abs(mu - 1.0 / 3.0) < 0.05, mu


def test_average_response_is_the_unbiased_random_walk():
    """Average response = product of the mean q's (1/N per step) summed over paths: the
    deterministic propagation with q = 1/N, i.e. the binomial kernel on the parity
    sublattice for N = 2 (and its N = 3 analogue). z-test against the sample spread
    (response_var), Bonferroni over the sites reached; exact zeros off the light cone."""
    W, H, samples = 64, 40, 400
    for N in (2, 3):
        m = QModel(neighbours=N, width=W, depth=H).compute(
            samples, rng=5 + N, observables={"response_mean": {"x0": 20, "depth0": 3}})
        mean = m.variables["response_mean"][1]
        var = m.variables["response_var"][1]
        qrows = np.full((H, N, W), 1.0 / N)
        _, exact = naive(1, N, 1.0, W, H, qrows, (20, 3, 1.0))
        if N == 2:
            k = np.arange(-10, 11)
            t = 10
            binom = np.where((k + t) % 2 == 0,
                             stats.binom.pmf((k + t) // 2, t, 0.5), 0.0)
            np.testing.assert_allclose(exact[3 + t - 1, 10:31], binom, atol=1e-15)
        live = var > 0
        assert np.all(mean[~live] == exact[~live])
        # z-test inside two diffusion widths, |x - x0| <= 2 sqrt(t) with t = depth - 3
        # steps (variance per step 2/N): there the response sums many paths. Near the
        # light cone it is a product of ~t q's, log-normal-like, and a sample mean of
        # 400 is far from normal (it undershoots: the mean sits in rare samples).
        t = np.arange(1, H + 1)[:, None] - 3
        bulk = live & (np.abs(np.arange(W) - 20)[None, :] <= 2 * np.sqrt(2 * np.maximum(t, 0) / N))
        z = (mean[bulk] - exact[bulk]) / np.sqrt(var[bulk] / samples)
        assert bulk.sum() > 300
        assert np.max(np.abs(z)) < z_bound(bulk.sum())


def test_single_sample_response_is_positive_and_not_self_averaging():
    """One sample's response (notes, "the un-averaged response function") stays >= 0
    and carries the whole overload at every depth; it is not self-averaging: the
    relative sample-to-sample spread sum_x Var G / sum_x <G>^2 = <Y2> / Y2(<G>) - 1
    tends to a positive constant instead of vanishing with depth."""
    W, H, samples = 256, 128, 200
    m = QModel(width=W, depth=H).compute(
        samples, rng=21, observables={"response_mean": {"force": 2.0},
                                      "response_sample": {"count": 5}})
    G = m.variables["response_sample"][1]
    assert np.all(G >= 0)
    np.testing.assert_allclose(G.sum(axis=2), 2.0, rtol=1e-12)
    mean = m.variables["response_mean"][1]
    var = m.variables["response_var"][1]
    spread = var.sum(axis=1) / (mean ** 2).sum(axis=1)
    for d in (16, 32, 64, 128):
        assert spread[d - 1] > 0.3, spread[d - 1]
    assert spread[127] > 0.7 * spread[31]


def test_centroid_wanders_and_participation_decays():
    """<[x]^2> ~ t^(1/2) and Y2 ~ t^(-1/2) for the single-sample response (notes,
    "Further results"), flat law N = 2, overload on the surface (t = depth).

    Slopes over depths 32..512 (light cone 512 = width / 2), 300 samples: centroid
    0.51-0.57 over four seeds (its sample-to-sample fluctuations are large: [x]^2 is a
    heavy-tailed single-sample quantity), Y2 -0.494 to -0.496; a fit from depth 8 gives
    0.55 / -0.48 (crossover from the lattice scale). Bands: +-0.1 for the centroid,
    +-0.05 for Y2.
    """
    m = QModel(width=1024, depth=512).compute(
        300, rng=4, observables={"centroid_var": {}, "participation": {}})
    d = m.coords["depth"][1]
    sel = d >= 32
    cv = m.variables["centroid_var"][1]
    y2 = m.variables["participation"][1]
    assert abs(loglog_slope(d[sel], cv[sel]) - 0.5) < 0.1
    assert abs(loglog_slope(d[sel], y2[sel]) + 0.5) < 0.05
