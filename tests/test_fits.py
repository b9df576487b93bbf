"""Tests of the compaction-law fits (glassgrain/fits.py).

References: synthetic data drawn from each law (noise-free and with Gaussian noise of
known sigma), the coverage of the reported 1-sigma intervals over many noisy sets, and a
small stochastic glassgrain run whose mean is known from the master-equation engine.

Tolerances
----------
- Noise-free recovery: 1e-6 relative.
- One noisy set: |value - true| < 4.0 stderr. 16 parameter checks (4 laws x up to 4
  parameters), Bonferroni at a family-wise p = 1e-3: two-sided z = 4.0.
- Coverage over n = 300 sets: the fraction of sets whose 1-sigma interval holds the true
  value is within 0.683 +- 3 sqrt(0.683 * 0.317 / n) = 0.683 +- 0.081 (binomial, 3 sigma;
  per-check false alarm 0.27 %, about 4 % over the 15 checks; seeds are fixed, so the
  outcome is deterministic).
"""

from __future__ import annotations

import json
import math
import os
import re

import numpy as np
import pytest

import glassgrain
from glassgrain import fits

T = np.logspace(0, 4, 41)
TRUE = {
    "knight": (0.8, 0.5, 0.7, 20.0),
    "stretched": (0.8, 0.5, 300.0, 0.4),
    "power": (0.8, 0.5, 5.0, 2.0),
    "free_volume": (0.8, 0.3, 0.5),
}
SIGMA = 2e-3


def synthetic(law, rng, sigma=SIGMA):
    y = fits.get_law(law).model(T, *TRUE[law])
    return y + rng.normal(0.0, sigma, T.size)


def values(res):
    return np.array([p["value"] for p in res["params"].values()])


def stderrs(res):
    return np.array([p["stderr"] for p in res["params"].values()])


# -- laws ---------------------------------------------------------------------------------
def test_law_parameter_names():
    assert fits.get_law("knight").param_names == ("rho_f", "delta_rho", "B", "tau")
    assert fits.get_law("stretched").param_names == ("rho_f", "delta_rho", "tau", "beta")
    assert fits.get_law("power").param_names == ("rho_f", "A", "t0", "beta")
    assert fits.get_law("free_volume").param_names == ("rho_f", "C_Phi_c2", "t0")
    with pytest.raises(ValueError, match="unknown law"):
        fits.get_law("kinght")


@pytest.mark.parametrize("law", list(TRUE))
def test_analytic_jacobian_matches_finite_differences(law):
    lw = fits.get_law(law)
    p = np.array(TRUE[law], dtype=float)
    jac = lw.jacobian(T, p)
    for i in range(p.size):
        h = 1e-6 * abs(p[i])
        up, dn = p.copy(), p.copy()
        up[i] += h
        dn[i] -= h
        fd = (lw.model(T, *up) - lw.model(T, *dn)) / (2 * h)
        np.testing.assert_allclose(jac[:, i], fd, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("law", list(TRUE))
def test_noise_free_data_recovered(law):
    y = fits.get_law(law).model(T, *TRUE[law])
    res = fits.fit_arrays(T, y, SIGMA, law)[law]
    assert res["converged"] and res["identifiable"], res["message"]
    np.testing.assert_allclose(values(res), TRUE[law], rtol=1e-6)
    assert res["chi2_red"] < 1e-10


@pytest.mark.parametrize("law", list(TRUE))
def test_noisy_data_recovered_within_reported_errors(law):
    rng = np.random.default_rng(2024)
    res = fits.fit_arrays(T, synthetic(law, rng), SIGMA, law)[law]
    assert res["converged"] and res["identifiable"], res["message"]
    z = (values(res) - TRUE[law]) / stderrs(res)
    assert np.all(np.abs(z) < 4.0), dict(zip(res["params"], z))
    assert res["aic"] == pytest.approx(res["chi2"] + 2 * len(TRUE[law]))
    assert res["chi2_red"] == pytest.approx(res["chi2"] / (T.size - len(TRUE[law])))


N_COVER = 300


def coverage(law, n=N_COVER, seed=7):
    rng = np.random.default_rng(seed)
    inside = []
    for _ in range(n):
        res = fits.fit_arrays(T, synthetic(law, rng), SIGMA, law)[law]
        assert res["converged"] and res["identifiable"], res["message"]
        inside.append(np.abs(values(res) - TRUE[law]) <= stderrs(res))
    return np.mean(inside, axis=0)


@pytest.mark.parametrize("law", list(TRUE))
def test_one_sigma_coverage(law):
    frac = coverage(law)
    half = 3 * math.sqrt(0.683 * 0.317 / N_COVER)
    print(f"{law} 1-sigma coverage over {N_COVER} sets: "
          f"{dict(zip(fits.get_law(law).param_names, frac.round(3)))}")
    assert np.all(np.abs(frac - 0.683) <= half), frac


# -- failures -----------------------------------------------------------------------------
def assert_reported_failure(res):
    assert not (res["converged"] and res["identifiable"])
    assert res["message"]
    assert all(math.isnan(p["stderr"]) for p in res["params"].values())
    if not res["converged"]:
        assert all(math.isnan(p["value"]) for p in res["params"].values())
        assert math.isnan(res["chi2_red"]) and math.isnan(res["aic"])


@pytest.mark.parametrize("seed", range(5))
def test_pure_noise_is_not_identifiable_for_knight(seed):
    rng = np.random.default_rng(seed)
    res = fits.fit_arrays(T, 0.5 + rng.normal(0, SIGMA, T.size), SIGMA, "knight")["knight"]
    assert_reported_failure(res)
    assert "identifiable" in res["message"] or "converge" in res["message"]


def test_tiny_max_nfev_is_not_converged():
    rng = np.random.default_rng(1)
    res = fits.fit_arrays(T, synthetic("knight", rng), SIGMA, "knight", max_nfev=1)["knight"]
    assert res["converged"] is False
    assert "maximum number of function evaluations" in res["message"]
    assert "last_iterate" in res
    assert_reported_failure(res)


# -- too few usable rows: refused, never "fitted" -----------------------------------------
def test_too_few_points_is_refused_saying_how_many_rows_each_law_needs():
    with pytest.raises(ValueError, match=r"^data: 4 usable rows of 4; .*knight needs 5 "
                                         r"\(it has 4 parameters\)"):
        fits.fit_arrays(T[:4], np.ones(4), SIGMA, "knight")
    # free_volume has three parameters: four rows are enough for it alone, not for "all"
    assert fits.fit_arrays(T[:4], np.ones(4) + T[:4], SIGMA,
                           "free_volume")["free_volume"]["n_points"] == 4
    with pytest.raises(ValueError) as info:
        fits.fit_arrays(T[:4], np.ones(4), SIGMA, "all")
    message = str(info.value)
    assert all(f"{law} needs 5" in message for law in ("knight", "stretched", "power"))
    assert "free_volume" not in message


def test_one_row_is_refused():
    with pytest.raises(ValueError, match=r"1 usable row of 1; .*free_volume needs 4"):
        fits.fit_arrays([1.0], [0.5], None, "all")


@pytest.mark.parametrize("t, y, kwargs, match", [
    # every row non-finite
    (T, np.full(T.size, np.nan), {}, r"0 usable rows of 41 \(dropped: 41 non-finite"),
    # all but three non-finite
    (T, np.where(np.arange(T.size) < 3, 0.5, np.nan), {},
     r"3 usable rows of 41 \(dropped: 38 non-finite"),
    # a time range that holds no output time
    (T, np.ones(T.size), {"time_range": (2e4, None)},
     r"0 usable rows of 41 \(dropped: 41 outside time_range \[20000.0, None\]\)"),
    # t <= 0 where a law needs ln t, after the non-finite rows
    (np.concatenate([-T[:3], [0.0], T[:1]]), np.concatenate([np.ones(4), [np.nan]]),
     {"law": "free_volume"},
     r"0 usable rows of 5 \(dropped: 1 non-finite time or value; 4 t <= 0"),
])
def test_rows_all_dropped_are_refused_saying_why(t, y, kwargs, match):
    kwargs = {"law": "knight", **kwargs}
    with pytest.raises(ValueError, match=match):
        fits.fit_arrays(t, y, SIGMA, **kwargs)


def test_dropped_rows_are_said_in_the_warnings():
    y = fits.get_law("knight").model(T, *TRUE["knight"])
    y[-5:] = np.nan                       # outputs after a triggered end
    t = np.concatenate([[0.0], T])
    res = fits.fit_arrays(t, np.concatenate([[0.3], y]), SIGMA, "all")
    for r in res.values():
        assert r["n_points"] == T.size - 5
        assert "5 rows of 42 dropped: non-finite time or value" in r["warnings"]
        assert "1 row of 42 dropped: t <= 0 (a law needs ln t)" in r["warnings"]
    # a time range is the caller's choice, not a warning
    res = fits.fit_arrays(T, fits.get_law("knight").model(T, *TRUE["knight"]), SIGMA,
                          "knight", time_range=(10.0, None))["knight"]
    assert res["warnings"] == []


def test_csv_and_dataset_with_too_few_rows_name_the_file_and_variable(tmp_path):
    path = write(tmp_path / "one.csv", "time,density\n1,0.5\n")
    with pytest.raises(ValueError, match=rf"^{re.escape(str(path))}: 1 usable row of 1"):
        fits.fit_csv(path)
    ds = run(engine="master")
    with pytest.raises(ValueError, match=r"^variable 'free_volume': 2 usable rows of 41 "
                                         r"\(dropped: 39 outside time_range"):
        fits.fit_dataset(ds, "free_volume", "knight", time_range=(None, 1.5))
    late = ds.copy(deep=True)
    late["density"][2:] = np.nan
    with pytest.raises(ValueError, match=r"^variable 'density': 2 usable rows of 41 "
                                         r"\(dropped: 39 non-finite"):
        fits.fit_dataset(late)


def test_cli_fit_of_one_row_exits_2_and_prints_no_fit(tmp_path, capsys):
    from glassgrain import cli

    path = write(tmp_path / "one.csv", "time,density\n1,0.5\n")
    assert cli.main(["fit", str(path)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert "1 usable row of 1" in err and len(err.strip().splitlines()) == 1


def test_free_volume_law_drops_nonpositive_times_for_all_laws():
    t = np.concatenate([[0.0], T])
    y = np.concatenate([[0.3], fits.get_law("knight").model(T, *TRUE["knight"])])
    res = fits.fit_arrays(t, y, SIGMA, "all")
    assert {r["n_points"] for r in res.values()} == {T.size}
    assert fits.fit_arrays(t, y, SIGMA, "knight")["knight"]["n_points"] == T.size + 1


# -- Datasets -----------------------------------------------------------------------------
SCENE = os.path.join(os.path.dirname(__file__), "..", "protocols", "compaction_granular.toml")
OVERRIDES = {"protocol[0].duration": 1e4, "run.times": {"log": [1.0, 1.0e4, 41]}}


def run(**kw):
    return glassgrain.run(glassgrain.load_scene(SCENE), subsystems=2000,
                          overrides=OVERRIDES, **kw)


def test_fit_dataset_stochastic_knight_chi2_in_predicted_band():
    """chi2_red of Knight's law on a seeded 4-replica run, against its distribution.

    The textbook band, chi2(37)/37 between its 5e-4 and 1 - 5e-4 quantiles = [0.41, 1.95],
    does not apply here: (i) the points of one replica are one trajectory, correlated in
    time (adjacent points 0.6-0.995), so a fit absorbs part of the noise; (ii) sigma is
    estimated from R = 4 replicas (t with 3 dof); (iii) Knight's law is only close to the
    trap model's mean. So the distribution is built from the pieces: the exact mean m(t)
    from the master engine; the single-replica covariance Sigma from 128 other replicas;
    draws of 4 replicas ~ N(m, Sigma), averaged, with their own standard error as sigma;
    chi2 of the Knight fit linearised about the best fit to m (Gauss-Newton residual
    projection, valid for errors of a few percent). The seeded run must lie between the
    5e-4 and 1 - 5e-4 quantiles of 20000 draws (p = 1e-3 two-sided).
    """
    ds = run(engine="stochastic", replicas=4, seed=11)
    res = fits.fit_dataset(ds, "density", "knight")["knight"]
    assert res["converged"] and res["identifiable"], res["message"]
    assert np.all(np.isfinite(values(res))) and np.all(np.isfinite(stderrs(res)))
    assert all(math.isfinite(p["stderr_jackknife"]) for p in res["params"].values())
    assert res["sigma_source"] == "standard error of the mean over 4 replicas"

    t = ds.time.values
    m = run(engine="master").density.values
    cov = np.cov(run(engine="stochastic", replicas=128, seed=12345).density.values.T)
    law = fits.get_law("knight")
    sem0 = np.sqrt(np.diag(cov) / 4)
    p0 = values(fits.fit_arrays(t, m, sem0, "knight")["knight"])
    f0, jac = law.model(t, *p0), law.jacobian(t, p0)
    rng = np.random.default_rng(99)
    reps = rng.multivariate_normal(m, cov, size=(20000, 4))
    ybar = reps.mean(axis=1)
    sem = reps.std(axis=1, ddof=1) / 2.0
    dof = t.size - 4
    chi = np.empty(len(ybar))
    for i, (y, s) in enumerate(zip(ybar, sem)):
        a, r = jac / s[:, None], (y - f0) / s
        coef, *_ = np.linalg.lstsq(a, r, rcond=None)
        chi[i] = np.sum((r - a @ coef) ** 2) / dof
    lo, hi = np.quantile(chi, [5e-4, 1 - 5e-4])
    print(f"knight chi2_red = {res['chi2_red']:.3f}; predicted p=1e-3 band "
          f"[{lo:.3f}, {hi:.3f}], median {np.median(chi):.3f}")
    assert lo <= res["chi2_red"] <= hi


def test_fit_dataset_master_is_unweighted_and_one_replica_is_refused():
    dm = run(engine="master")
    res = fits.fit_dataset(dm, law="knight")["knight"]
    assert res["converged"] and not res["weighted"]
    assert math.isnan(res["chi2_red"]) and math.isfinite(res["aic"])
    assert "not meaningful" in res["sigma_source"]
    weighted = fits.fit_dataset(dm, law="knight", sigma=1e-3)["knight"]
    assert weighted["weighted"] and math.isfinite(weighted["chi2_red"])
    ds1 = run(engine="stochastic", replicas=1, seed=3)
    with pytest.raises(ValueError, match="replica"):
        fits.fit_dataset(ds1)
    with pytest.raises(ValueError, match="no variable"):
        fits.fit_dataset(dm, var="densty")


# -- impossible asymptotes ----------------------------------------------------------------
RHO_STAR_SCENE = 1.0       # model.rho_star of protocols/compaction_granular.toml


def test_knight_asymptote_above_rho_star_is_flagged_in_result_table_and_json(tmp_path):
    """On the master engine's compaction curve (no noise) Knight's law extrapolates to
    rho_f ~ 1.46 > rho* = 1, the random-close-packing bound the density cannot pass."""
    ds = run(engine="master")
    assert float(ds.attrs["model_rho_star"]) == RHO_STAR_SCENE
    res = fits.fit_dataset(ds)
    knight = res["knight"]
    assert knight["converged"]
    rho_f, se = knight["params"]["rho_f"]["value"], knight["params"]["rho_f"]["stderr"]
    assert rho_f > RHO_STAR_SCENE + 5 * se
    flagged = [w for w in knight["warnings"] if w.startswith("rho_f")]
    assert len(flagged) == 1
    assert (f"rho_f = {rho_f:.6g} is above the largest value variable 'density' can "
            f"take, 1 (by {(rho_f - 1) / se:.3g} stderr)") in flagged[0]
    # the flag is the comparison with rho*, law by law, not a property of Knight's law
    for name, r in res.items():
        v = r["params"]["rho_f"]["value"]
        has_flag = any(w.startswith("rho_f") for w in r["warnings"])
        assert has_flag == (v > RHO_STAR_SCENE), name
    assert "WARNING: " + flagged[0] in fits.format_table(res)
    fits.write_json(res, tmp_path / "fits.json")
    doc = json.loads((tmp_path / "fits.json").read_text())
    assert flagged[0] in doc["knight"]["warnings"]
    # the free volume Phi = rho* - rho cannot be negative: the same fit, mirrored
    phi = fits.fit_dataset(ds, "free_volume", "knight")["knight"]
    assert phi["params"]["rho_f"]["value"] == pytest.approx(RHO_STAR_SCENE - rho_f,
                                                            rel=1e-6)
    assert any("is below the smallest value variable 'free_volume' can take, 0" in w
               for w in phi["warnings"])


def test_asymptote_bound_states_its_distance_in_stderr():
    rng = np.random.default_rng(8)
    y = synthetic("knight", rng)
    free = fits.fit_arrays(T, y, SIGMA, "knight")["knight"]
    v, se = free["params"]["rho_f"]["value"], free["params"]["rho_f"]["stderr"]
    assert free["warnings"] == []
    far = fits.fit_arrays(T, y, SIGMA, "knight", y_range=(None, v - 4 * se))["knight"]
    assert len(far["warnings"]) == 1 and "(by 4 stderr)" in far["warnings"][0]
    near = fits.fit_arrays(T, y, SIGMA, "knight", y_range=(None, v - se))["knight"]
    assert "(by 1 stderr, within its error)" in near["warnings"][0]
    assert fits.fit_arrays(T, y, SIGMA, "knight",
                           y_range=(v - 1.0, v + se))["knight"]["warnings"] == []
    # the bound flags, it does not change the fit
    assert values(far) == pytest.approx(values(free), rel=1e-12)


# -- non-monotone data --------------------------------------------------------------------
def _bound(n):
    from scipy import stats
    return stats.norm.isf(fits.MONOTONE_ALPHA / (n * (n - 1) / 2))


def test_monotone_noisy_data_rarely_warn():
    """False alarms: the bound is Bonferroni over all n(n-1)/2 pairs at a family-wise
    1e-3, so each set warns with probability <= 1e-3; over 1000 sets, P(>= 6 warnings)
    <= 6e-4 (binomial)."""
    rng = np.random.default_rng(21)
    curve = fits.get_law("knight").model(T, *TRUE["knight"])
    s = np.full(T.size, SIGMA)
    warned = sum(fits._monotone_warning(T, curve + rng.normal(0, SIGMA, T.size), s, True,
                                        None) is not None for _ in range(1000))
    assert warned <= 5


def test_a_hump_beyond_the_noise_warns():
    """A Kovacs-like hump of 25 sigma at late times, where the curve is flat: the test
    statistic, the fall after it over sqrt(2) sigma, must clear the bound by 5 of its
    unit standard deviations (noise-free value checked) for the check to be sure."""
    curve = fits.get_law("knight").model(T, *TRUE["knight"])
    hump = 25 * SIGMA * np.exp(-np.log(T / 3e3) ** 2 / 0.1)
    s = np.full(T.size, SIGMA)
    peak = int(np.argmax(curve + hump))
    exact_z = np.max((curve + hump)[peak] - (curve + hump)[peak:]) / (np.sqrt(2) * SIGMA)
    assert exact_z > _bound(T.size) + 5
    rng = np.random.default_rng(22)
    res = fits.fit_arrays(T, curve + hump + rng.normal(0, SIGMA, T.size), SIGMA, "all")
    for r in res.values():
        assert sum("not monotone" in w for w in r["warnings"]) == 1, r["warnings"]
    assert "WARNING: the data are not monotone" in fits.format_table(res)
    # with sigma estimated from 4 replicas (Student t, 3 dof) the same fall is within
    # the noise: the bound is then far larger
    assert fits._monotone_warning(T, curve + hump, s, True, 3) is None


def test_exact_data_warn_on_any_reversal_beyond_rounding():
    curve = fits.get_law("knight").model(T, *TRUE["knight"])
    assert fits.fit_arrays(T, curve, None, "knight")["knight"]["warnings"] == []
    dipped = curve.copy()
    dipped[20] = curve[19] - 1e-4 * np.ptp(curve)
    (warning,) = fits.fit_arrays(T, dipped, None, "knight")["knight"]["warnings"]
    assert f"t = {T[20]:.4g}" in warning and "rise" in warning


def test_kovacs_energy_is_not_monotone():
    """After the switch to T2 the energy of a Kovacs run rises again (the memory
    effect): a compaction law fitted over the whole history must say so."""
    ds = glassgrain.run(os.path.join(os.path.dirname(SCENE), "kovacs_glass.toml"),
                        engine="master")
    res = fits.fit_dataset(ds, "energy", "knight")["knight"]
    assert any("not monotone" in w for w in res["warnings"])


# -- the free-volume law on the compaction scene ------------------------------------------
def test_free_volume_converges_on_the_default_compaction_output():
    """The shipped scene as `glassgrain run` writes it (auto: the master engine, 1e0 to
    1e6 taps). Its optimum lies at t0 ~ 1e-49 (moved in ln t0, it is reached), where the
    parameters are not identifiable and rho_f is far above rho*: converged, flagged."""
    ds = glassgrain.run(glassgrain.load_scene(SCENE))
    assert ds.attrs["engine"] == "master"
    res = fits.fit_dataset(ds, law="free_volume")["free_volume"]
    assert res["converged"], res["message"]
    p = res["params"]
    assert p["t0"]["value"] < 1e-30
    assert not res["identifiable"]
    assert any(w.startswith("rho_f") and "above" in w for w in res["warnings"])
    # a finite optimum: strictly better than the law's limit t0 -> 0 (a line in ln t)
    t, y = ds["time"].values, ds["density"].values
    a = np.vstack([np.ones_like(t), np.log(t)]).T
    line = np.sum((a @ np.linalg.lstsq(a, y, rcond=None)[0] - y) ** 2)
    fit = fits.get_law("free_volume").model(t, *values(res))
    assert np.sum((fit - y) ** 2) < 0.99 * line
    # late times, where the law holds: converged and identifiable
    late = fits.fit_dataset(ds, law="free_volume", time_range=(1e3, None))["free_volume"]
    assert late["converged"] and late["identifiable"], late["message"]


def test_free_volume_without_a_finite_optimum_is_reported_not_converged():
    """The first 1e4 taps bend less in ln t than the law does for any finite t0: its
    infimum is the limit t0 -> 0, so the fit is not converged and a warning says why.
    An exact straight line in ln t is the limit itself."""
    line = 0.4 + 0.03 * np.log(T)
    for res in (fits.fit_dataset(run(engine="master"), law="free_volume")["free_volume"],
                fits.fit_arrays(T, line, None, "free_volume")["free_volume"]):
        assert res["converged"] is False
        assert_reported_failure(res)
        assert "limit t0 -> 0" in res["message"]
        assert any("limit t0 -> 0" in w for w in res["warnings"])
        assert "last_iterate" in res


# -- CSV ----------------------------------------------------------------------------------
def write(path, text):
    path.write_text(text)
    return path


def test_fit_csv_good_file(tmp_path):
    rng = np.random.default_rng(5)
    y = synthetic("knight", rng)
    lines = ["time,density,sigma"] + [f"{float(a)!r},{float(b)!r},{SIGMA!r}" for a, b in zip(T, y)]
    res = fits.fit_csv(write(tmp_path / "good.csv", "\n".join(lines) + "\n"), "knight")
    direct = fits.fit_arrays(T, y, SIGMA, "knight")
    np.testing.assert_allclose(values(res["knight"]), values(direct["knight"]), rtol=1e-12)
    assert res["knight"]["weighted"]
    lines = ["density,time"] + [f"{float(b)!r},{float(a)!r}" for a, b in zip(T, y)]
    res = fits.fit_csv(write(tmp_path / "nosigma.csv", "\n".join(lines)), "knight")
    assert res["knight"]["converged"] and not res["knight"]["weighted"]


@pytest.mark.parametrize("text, match", [
    ("time,sigma\n1,0.1\n2,0.1\n", r"bad\.csv: missing column 'density'"),
    ("time,density\n1,0.5\n2,abc\n3,0.6\n", r"bad\.csv: row 3, column 'density': 'abc'"),
    ("time,density\n\n1,0.5\n2,0.6,\n3,\n", r"bad\.csv: row 5, column 'density'"),
    ("time,density,sigma\n1,0.5,0.1\n2,0.6,0\n", r"bad\.csv: row 3, column 'sigma'"),
    ("1,0.5\n2,0.6\n", r"bad\.csv: no header"),
    ("", r"bad\.csv: empty"),
    ("time,density\n", r"bad\.csv: no data rows"),
])
def test_fit_csv_bad_files_name_file_and_problem(tmp_path, text, match):
    with pytest.raises(ValueError, match=match):
        fits.fit_csv(write(tmp_path / "bad.csv", text), "knight")


# -- comparison and output ----------------------------------------------------------------
def test_compare_format_and_json(tmp_path):
    rng = np.random.default_rng(3)
    res = fits.fit_arrays(T, synthetic("stretched", rng), SIGMA, "all")
    ranking = fits.compare(res)
    assert ranking[0]["law"] == "stretched"
    aics = [r["aic"] for r in ranking if math.isfinite(r["aic"])]
    assert aics == sorted(aics)
    assert sum(r["weight"] for r in ranking if math.isfinite(r["weight"])) == pytest.approx(1)
    table = fits.format_table(res)
    for name in fits.LAWS:
        assert name in table
    assert "±" in table and "rank" in table
    path = tmp_path / "fits.json"
    res["knight_fail"] = fits.fit_arrays(T, synthetic("knight", rng), SIGMA, "knight",
                                         max_nfev=1)["knight"]
    fits.write_json(res, path)
    doc = json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(c))
    # the file maps each law to its result (the FIT.json contract)
    assert set(doc) == set(res)
    assert doc["knight_fail"]["params"]["B"]["stderr"] is None
    assert doc["knight_fail"]["converged"] is False
    assert doc["knight_fail"]["aic_rank"] == len(res)
    assert doc["stretched"]["aic_rank"] == 1
    for name in fits.LAWS:
        assert {"params", "chi2_red", "aic", "converged"} <= set(doc[name])
    assert os.listdir(tmp_path) == ["fits.json"]


def test_compare_refuses_different_data():
    rng = np.random.default_rng(4)
    y = synthetic("knight", rng)
    a = fits.fit_arrays(T, y, SIGMA, "knight")
    b = fits.fit_arrays(T, y, SIGMA, "power", time_range=(10, None))
    with pytest.raises(ValueError, match="different data"):
        fits.compare({**a, **b})
