"""Continuum scalar model and the biased (Edwards arching) pile model.

Physics from the notes (``reference/000_c6d8ca32fd9d0b81.txt``), section "The Scalar
Model II: Continuous limit and perturbation theory":

* eq. (liudiff)  ``d_t w + d_x(v w) = rho + D0 d_xx w``, with the depth ``t`` playing the
  role of time, a noise ``v`` of zero mean and correlations
  ``<v(x,t) v(x',t')> = sigma^2 g_x(x-x') g_t(t-t')`` (correlation lengths ``l_x``,
  ``l_t``);
* Ito reading (the discrete q-model): the averaged response is the bare heat kernel,
  ``G = G0``, eqs. (Q1)-(Q2), so the average spreads with ``D0``;
* Stratonovich reading (``l_t -> 0`` but not below the grain size): the average spreads
  with a renormalised constant, eq. (Dchapeau) ``D_R = D0 + sigma^2 Lambda / 2``, with
  ``Lambda = pi / a`` the Brillouin-zone cut-off;
* the biased model, eq. (epe) ``d_t w + d_x[V0 sign(x) w] = rho + D0 d_xx w`` under a pile
  of slope ``1/c`` and its ``D0 = 0`` profile, eq. (eps).

On the coefficient of eq. (Dchapeau)
------------------------------------
With the notes' own definitions (``<v(q,t) v(q',t')> = 2 pi sigma^2 delta(q+q') g_t`` and
``int g_t = 1``, i.e. ``int g_x dx = 1``; sharp cut-off ``|q| < Lambda``, so that
``g_x(r) = sin(Lambda r) / (pi r)`` and ``g_x(0) = Lambda / pi``) the Ito-Stratonovich
conversion of eq. (liudiff) is exact and short: writing ``dV = v dt``,
``w o dV = w dV + d[w, V] / 2`` with ``d[w(x), V(x)] = -sigma^2 g_x(0) d_x w dt``, so the
averaged field obeys ``d_t <w> = (D0 + sigma^2 g_x(0) / 2) d_xx <w>``, i.e.

    D_R = D0 + sigma^2 g_x(0) / 2 = D0 + sigma^2 Lambda / (2 pi) = D0 + sigma^2 / (2 l_x)

(the diffusion constant of a tracer carried by a white-in-time flow: half the
time-integrated velocity variance at one point).  The notes' ``sigma^2 Lambda / 2`` is
``pi`` times larger: their Novikov formula (novi1) integrates with ``dq`` where the
functional derivative of (novi3) (taken with ``delta v_p / delta v_k = 2 pi delta(p-k)``)
requires ``dq / 2 pi``, and their convolution (convo_q) keeps ``q`` inside the zone, which
halves the result.  The simulations of :class:`ScalarContinuum` (whose mean is exactly
solvable, see below) follow ``sigma^2 g_x(0) / 2`` and reject ``sigma^2 Lambda / 2`` by
many standard errors; both numbers are written to the attributes.

Numerical schemes
-----------------
:class:`ScalarContinuum`: periodic grid of ``N = width / dx`` cells, finite-volume flux
form (so the total weight changes only by the source ``rho * width * dt`` per step, exact to
rounding).  Face flux ``F_{i+1/2} = dV_{i+1/2} (w_i + w_{i+1}) / 2 - D0 dt (w_{i+1} - w_i)
/ dx``, where ``dV`` is the noise integrated over one depth step: Gaussian, independent
between steps (white in depth), band-limited in ``x`` (flat spectrum for ``|k| < Lambda``
on the periodic box, drawn in NumPy batches and synthesised by an inverse FFT).

* ``reading="ito"``: Euler-Maruyama (the flux uses the weight at the start of the step,
  so ``dV`` is independent of it, as in the q-model).  Its mean obeys the discrete heat
  equation exactly, so ``D_R = D0`` for any ``dx``, ``dt``.
* ``reading="stratonovich"``: stochastic Heun (trapezoidal predictor-corrector with the
  same ``dV`` in both stages), the standard scheme converging to the Stratonovich reading
  (Wong-Zakai limit of noise smooth over ``l_t -> 0``).  Its mean propagator is exact
  too: ``M = 1 + A + A^2/2 + E[B^2]/2`` with ``A`` the diffusion step and ``B`` the noise
  step, and ``E[B^2] = sigma^2 g(dx) dt Delta_2dx`` (the wide Laplacian, weighted by the
  correlation of *neighbouring* faces).  Hence the scheme's variance grows exactly as
  ``2 (D0 + sigma^2 g(dx) / 2) t`` for any ``dt`` (no depth-step error in ``D_R``; the
  ``O(dt)`` error of Heun sits in the fourth cumulant), and the spatial error of ``D_R`` is
  ``sigma^2 (g(0) - g(dx)) / 2 = sigma^2 g(0) (Lambda dx)^2 / 12 + O(dx^4)``: second
  order in ``dx``.  The noise must be resolved, ``l_x > dx`` (white-on-the-grid noise,
  ``g(dx) = 0``, would not renormalise ``D`` at all with this stencil).

:class:`ScalarPile`: finite-volume flux form on ``[-X, X]`` (zero flux at the walls, a face
at ``x = 0`` where the velocity ``V0 sign(x)`` diverges so no weight crosses the axis),
MUSCL upwind reconstruction with the monotonised-central limiter, central diffusion,
SSP-RK2 in depth, and the source ``rho`` on the pile ``|x| <= c t`` integrated exactly over
each cell and step, so the total weight equals the weight of the pile above to rounding.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from glassgrain.rng import child_generator, entropy_string, root_sequence

__all__ = ["ScalarContinuum", "ScalarPile", "pile_profile_analytic"]

READINGS = ("stratonovich", "ito")


# -- validation helpers ---------------------------------------------------------------------
def _finite(name, value):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def _positive(name, value):
    v = _finite(name, value)
    if v <= 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return v


def _nonnegative(name, value):
    v = _finite(name, value)
    if v < 0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return v


def _attrs(long_name, **extra):
    a = {"long_name": long_name, "units": "1"}
    a.update(extra)
    return a


# -- numba kernels (private; arrays in, arrays out) -----------------------------------------
@numba.njit(cache=True)
def _flux_increment(u, dv, dt, dx, D0, out):
    """out_i = -(F_{i+1/2} - F_{i-1/2}) / dx on the periodic ring, face i+1/2 = dv[i]."""
    n = u.shape[0]
    kd = D0 * dt / dx
    # Face n-1/2 (between cell n-1 and cell 0) closes the ring.
    f_prev = dv[n - 1] * 0.5 * (u[n - 1] + u[0]) - kd * (u[0] - u[n - 1])
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        f = dv[i] * 0.5 * (u[i] + u[j]) - kd * (u[j] - u[i])
        out[i] = -(f - f_prev) / dx
        f_prev = f


@numba.njit(cache=True)
def _advance(w, g, noise, dt, dx, D0, rho, heun, k1, k2, tmp):
    """Advance the load field ``w`` (source ``rho``) and the response ``g`` (no source)
    over ``noise.shape[0]`` depth steps, in place, with the same noise increments.

    ``heun`` selects the stochastic Heun (Stratonovich) scheme, otherwise Euler-Maruyama
    (Ito).  ``noise[s, i]`` is the integrated velocity ``dV`` on face i+1/2 at step s."""
    n = w.shape[0]
    src = rho * dt
    for s in range(noise.shape[0]):
        dv = noise[s]
        for field in range(2):
            u = w if field == 0 else g
            q = src if field == 0 else 0.0
            _flux_increment(u, dv, dt, dx, D0, k1)
            if heun:
                for i in range(n):
                    tmp[i] = u[i] + k1[i] + q
                _flux_increment(tmp, dv, dt, dx, D0, k2)
                for i in range(n):
                    u[i] += 0.5 * (k1[i] + k2[i]) + q
            else:
                for i in range(n):
                    u[i] += k1[i] + q


@numba.njit(cache=True)
def _antideriv_overlap(y, xa, h):
    """int_{-inf}^{y} clip(s - xa, 0, h) ds (the overlap of [xa, xa+h] with [., s])."""
    if y <= xa:
        return 0.0
    if y <= xa + h:
        return 0.5 * (y - xa) ** 2
    return 0.5 * h * h + h * (y - xa - h)


@numba.njit(cache=True)
def _pile_source(xl, h, c, t0, t1, rho, out):
    """Cell and step average of rho * 1{|x| <= c t} over [t0, t1] (exact).

    For a cell [a, a+h] at x >= 0 the covered length at depth s is clip(c s - a, 0, h); its
    depth integral is (F(c t1) - F(c t0)) / c with F the antiderivative above."""
    n = out.shape[0]
    dtt = t1 - t0
    for i in range(n):
        a = xl + i * h
        b = a + h
        if a >= 0.0:
            lo = a
        elif b <= 0.0:
            lo = -b
        else:  # a cell straddling the axis (not used: there is a face at 0)
            lo = 0.0
        cover = (_antideriv_overlap(c * t1, lo, h) - _antideriv_overlap(c * t0, lo, h)) / c
        out[i] = rho * cover / (h * dtt)


@numba.njit(cache=True)
def _mc_slope(dl, dr):
    """Monotonised-central limited slope (cell units)."""
    if dl * dr <= 0.0:
        return 0.0
    s = 1.0 if dl > 0.0 else -1.0
    a = abs(dl)
    b = abs(dr)
    m = 0.5 * (a + b)
    if 2.0 * a < m:
        m = 2.0 * a
    if 2.0 * b < m:
        m = 2.0 * b
    return s * m


@numba.njit(cache=True)
def _pile_rhs(u, face_v, h, D0, out):
    """-(F_{i+1/2} - F_{i-1/2}) / h with zero flux at the walls.

    Advective flux: upwind MUSCL with MC limiter (ghost cells hold 0: no material beyond
    the walls); diffusive flux: central."""
    n = u.shape[0]
    prev = 0.0
    for f in range(n - 1):  # interior face between cell f and f+1
        vf = face_v[f]
        if vf > 0.0:
            ul = u[f - 1] if f >= 1 else 0.0
            wf = u[f] + 0.5 * _mc_slope(u[f] - ul, u[f + 1] - u[f])
            fa = vf * wf
        elif vf < 0.0:
            ur = u[f + 2] if f + 2 < n else 0.0
            wf = u[f + 1] - 0.5 * _mc_slope(u[f + 1] - u[f], ur - u[f + 1])
            fa = vf * wf
        else:
            fa = 0.0
        flux = fa - D0 * (u[f + 1] - u[f]) / h
        out[f] = -(flux - prev) / h
        prev = flux
    out[n - 1] = -(0.0 - prev) / h


@numba.njit(cache=True)
def _pile_integrate(w, face_v, xl, h, c, rho, D0, dt, nsteps):
    """SSP-RK2 in depth from 0 to nsteps * dt; the exact step-averaged source enters
    both stages (so the weight added per step is exact)."""
    n = w.shape[0]
    k1 = np.empty(n)
    k2 = np.empty(n)
    tmp = np.empty(n)
    src = np.empty(n)
    for s in range(nsteps):
        _pile_source(xl, h, c, s * dt, (s + 1) * dt, rho, src)
        _pile_rhs(w, face_v, h, D0, k1)
        for i in range(n):
            tmp[i] = w[i] + dt * (k1[i] + src[i])
        _pile_rhs(tmp, face_v, h, D0, k2)
        for i in range(n):
            w[i] += 0.5 * dt * (k1[i] + k2[i]) + dt * src[i]
    return w


# -- noise ------------------------------------------------------------------------------------
def _band_modes(width, correlation_length):
    """Number M of modes k_m = 2 pi m / width, m >= 1, with k_m < Lambda = pi / l_x."""
    lam = math.pi / correlation_length
    return int(math.ceil(width * lam / (2.0 * math.pi) * (1.0 - 1e-12))) - 1


def band_correlation(r, width, correlation_length):
    """Spatial correlation g(r) of the periodic band-limited noise actually drawn:
    ``g(r) = (1 + 2 sum_{m=1}^{M} cos(2 pi m r / width)) / width`` (-> sin(Lambda r)/(pi r)
    as width -> infinity; int g = 1 over the box)."""
    m = np.arange(1, _band_modes(width, correlation_length) + 1)
    r = np.asarray(r, dtype=float)
    return (1.0 + 2.0 * np.cos(2.0 * np.pi * np.multiply.outer(r, m) / width).sum(-1)) / width


def _synth(z, n, n_modes, width):
    """Face values of the band-limited field for standard normals z (..., 2 M + 1):
    ``xi(x) = (z_0 + sqrt(2) sum_m [z_m cos(k_m x) + z_{M+m} sin(k_m x)]) / sqrt(width)``,
    so that ``E[xi(x) xi(x')] = g(x - x')`` (:func:`band_correlation`)."""
    z = np.asarray(z, dtype=float)
    spec = np.zeros(z.shape[:-1] + (n // 2 + 1,), dtype=complex)
    spec[..., 0] = z[..., 0] * (n / math.sqrt(width))
    spec[..., 1:n_modes + 1] = (z[..., 1:n_modes + 1] - 1j * z[..., n_modes + 1:]) * (
        n / math.sqrt(2.0 * width))
    return np.fft.irfft(spec, n=n, axis=-1)


def _draw_noise(gen, nsteps, n, n_modes, width, amp):
    """dV at the n faces for nsteps steps: Gaussian, covariance amp^2 g(x - x')."""
    return amp * _synth(gen.standard_normal((nsteps, 2 * n_modes + 1)), n, n_modes, width)


# -- the continuum scalar model ---------------------------------------------------------------
class ScalarContinuum:
    """Stochastic continuum scalar model, eq. (liudiff) of the notes, on a periodic grid.

    ``d_t w + d_x(v w) = rho + D0 d_xx w``, ``t`` the depth.  Configure, then
    :meth:`compute`; results in :attr:`variables`, :attr:`coords`, :attr:`attrs`
    (name -> (dims, values, attrs), ready for :func:`glassgrain.output.make_dataset`).

    Parameters
    ----------
    D0 : float, >= 0
        Bare diffusion constant.
    sigma : float, >= 0
        Noise amplitude: ``<v(x,t) v(x',t')> = sigma^2 g_x(x-x') delta(t-t')`` with
        ``int g_x dx = 1`` (the notes' normalisation, ``<v_q v_q'> = 2 pi sigma^2
        delta(q+q')``).
    correlation_length : float, > dx
        The notes' ``l_x``: the noise spectrum is flat for ``|k| < Lambda = pi / l_x``
        (the notes' Brillouin-zone cut-off with ``l_x = a``) and zero beyond, so
        ``g_x(r) = sin(Lambda r) / (pi r)``, ``g_x(0) = 1 / l_x``.  White in depth
        (``l_t -> 0``).
    reading : {"stratonovich", "ito"}
        How the product ``v w`` is read (notes, "Ito vs. Stratonovitch").  "ito" needs
        ``D0 >= sigma^2 g_x(0) / 2`` (otherwise the Ito equation is ill-posed: its
        Stratonovich twin would have a negative bare diffusion constant).
    width : float, > 0
        Period of the box in ``x``.
    depth : float, > 0
        Depth to integrate to.
    dx : float, > 0
        Cell size; ``width / dx`` must be an integer (to 1e-9).
    dt : float or None
        Depth step (<= the stability bound ``0.5 dx^2 / (D0 + sigma^2 g_x(0))``); None
        picks a quarter of that bound.  Rounded down so that the recorded depths fall on
        steps.
    rho : float, >= 0
        Density (uniform source); the weight starts at 0 at the free surface.
    n_depths : int, > 0
        Number of recorded depths after ``t = 0``.
    """

    def __init__(self, D0=0.5, sigma=0.3, correlation_length=1.0, reading="stratonovich",
                 width=64.0, depth=32.0, dx=0.25, dt=None, rho=1.0, n_depths=32):
        self.D0 = _nonnegative("D0", D0)
        self.sigma = _nonnegative("sigma", sigma)
        self.correlation_length = _positive("correlation_length", correlation_length)
        if reading not in READINGS:
            raise ValueError(f"reading must be one of {READINGS}, got {reading!r}")
        self.reading = reading
        self.width = _positive("width", width)
        self.depth = _positive("depth", depth)
        self.dx = _positive("dx", dx)
        self.rho = _nonnegative("rho", rho)
        if isinstance(n_depths, bool) or not isinstance(n_depths, (int, np.integer)) \
                or n_depths < 1:
            raise ValueError(f"n_depths must be a positive integer, got {n_depths!r}")
        self.n_depths = int(n_depths)
        n = self.width / self.dx
        if abs(n - round(n)) > 1e-9 * n or round(n) < 4:
            raise ValueError(f"dx must divide width into an integer number (>= 4) of cells, "
                             f"got width / dx = {n}")
        self.n_cells = int(round(n))
        if self.correlation_length <= self.dx:
            raise ValueError(f"correlation_length must be > dx = {self.dx} (the noise must "
                             f"be resolved), got {correlation_length!r}")
        self.n_modes = _band_modes(self.width, self.correlation_length)
        if 2 * self.n_modes + 1 > self.n_cells:
            raise ValueError(f"correlation_length must be > dx = {self.dx}, got "
                             f"{correlation_length!r}")
        self.g0 = float(band_correlation(0.0, self.width, self.correlation_length))
        self.g_dx = float(band_correlation(self.dx, self.width, self.correlation_length))
        if reading == "ito" and self.D0 < 0.5 * self.sigma ** 2 * self.g0 * (1 - 1e-12):
            raise ValueError(f"D0 must be >= sigma^2 g_x(0) / 2 = "
                             f"{0.5 * self.sigma ** 2 * self.g0:.6g} for reading='ito' "
                             f"(otherwise the Ito equation is ill-posed), got {D0!r}")
        bound = 0.5 * self.dx ** 2 / (self.D0 + self.sigma ** 2 * self.g0) \
            if self.D0 + self.sigma ** 2 > 0 else self.depth
        if dt is None:
            dt_req = 0.25 * bound
        else:
            dt_req = _positive("dt", dt)
            if dt_req > bound * (1 + 1e-12):
                raise ValueError(f"dt must be <= 0.5 dx^2 / (D0 + sigma^2 g_x(0)) = "
                                 f"{bound:.6g} (stability), got {dt!r}")
        rec = self.depth / self.n_depths
        self.steps_per_depth = max(1, int(math.ceil(rec / dt_req * (1 - 1e-12))))
        self.dt = rec / self.steps_per_depth
        self.variables = {}
        self.coords = {}
        self.attrs = {}

    # predictions ----------------------------------------------------------------------------
    @property
    def Lambda(self):
        """The notes' cut-off Lambda = pi / l_x."""
        return math.pi / self.correlation_length

    def predicted_diffusion(self, kind="continuum"):
        """D_R predicted for this run.

        kind = "continuum": the SPDE's exact value, ``D0 + sigma^2 g(0) / 2`` with ``g(0)``
        of the noise drawn on this box (Stratonovich), ``D0`` (Ito);
        "scheme": the discrete scheme's exact value, ``D0 + sigma^2 g(dx) / 2`` (Heun), ``D0``
        (Euler-Maruyama);
        "infinite": the continuum value for an infinite box, ``D0 + sigma^2 Lambda/(2 pi)``;
        "notes": eq. (Dchapeau) read literally, ``D0 + sigma^2 Lambda / 2``."""
        s2 = self.sigma ** 2
        if kind == "notes":
            return self.D0 + 0.5 * s2 * self.Lambda
        if self.reading == "ito":
            return self.D0
        if kind == "continuum":
            return self.D0 + 0.5 * s2 * self.g0
        if kind == "scheme":
            return self.D0 + 0.5 * s2 * self.g_dx
        if kind == "infinite":
            return self.D0 + 0.5 * s2 * self.Lambda / math.pi
        raise ValueError(f"kind must be continuum, scheme, infinite or notes, got {kind!r}")

    # compute ----------------------------------------------------------------------------------
    def __repr__(self):
        return (f"ScalarContinuum(D0={self.D0!r}, sigma={self.sigma!r}, "
                f"correlation_length={self.correlation_length!r}, reading={self.reading!r}, "
                f"width={self.width!r}, depth={self.depth!r}, dx={self.dx!r})")

    def parse_observables(self, observables):
        """Check an observables request (names or name -> options) and return
        (observables, x0, force, fit_start); ValueError names what is wrong."""
        known = ("response_mean", "response_width", "diffusion_renormalised", "weight_mean")
        if isinstance(observables, str):
            observables = (observables,)
        if not isinstance(observables, dict):
            observables = {k: {} for k in observables}
        for k, opts in observables.items():
            if k not in known:
                raise ValueError(f"observables: unknown observable {k!r}, allowed {known}")
            if opts is None:
                observables[k] = {}
            elif not isinstance(opts, dict):
                raise ValueError(f"observables: options of {k!r} must be a dict, got {opts!r}")
        opts = {}
        for k in ("response_mean", "response_width", "diffusion_renormalised"):
            opts.update(observables.get(k, {}))
        extra = set(opts) - {"x0", "force", "fit_start"}
        if extra:
            raise ValueError(f"observables: unknown options {sorted(extra)} (allowed x0, "
                             f"force, fit_start)")
        x0 = _finite("x0", opts.get("x0", 0.0))
        force = _positive("force", opts.get("force", 1.0))
        fit_start = _nonnegative("fit_start", opts.get("fit_start", 0.0))
        if fit_start >= 1:
            raise ValueError(f"fit_start must be a fraction of depth in [0, 1), got "
                             f"{fit_start!r}")
        return dict(observables), x0, force, fit_start

    def compute(self, samples, rng=None, observables=("response_mean", "response_width",
                                                        "weight_mean"), progress=None):
        """Integrate ``samples`` independent noise realisations to ``depth``.

        Parameters
        ----------
        samples : int, > 0 (>= 2 for standard errors)
        rng : None, int, SeedSequence or Generator
            Root of the run; sample s uses ``child_generator(root, s)``.
        observables : dict name -> options (or an iterable of names)
            "response_mean" {x0=0, force=1}: the averaged response ``force * <G(x,t|x0,0)>``;
            "response_width" {fit_start=0}: variance of the averaged response (about x0,
            wrapped to the box) with its standard error, and the fitted ``D_R`` (least
            squares slope of the width against depth over ``t >= fit_start * depth``,
            halved) as ``diffusion_renormalised`` with ``diffusion_renormalised_stderr``
            (delta method over samples: the depths' correlations are accounted for);
            "diffusion_renormalised": the same scalars alone; "weight_mean": the mean weight
            per unit width, ``rho * t`` (exactly, flux form).
        progress : callable(done, total) or None
        """
        if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) \
                or samples < 1:
            raise ValueError(f"samples must be a positive integer, got {samples!r}")
        obs, x0, force, fit_start = self.parse_observables(observables)
        root = root_sequence(rng)
        n, h, L = self.n_cells, self.dx, self.width
        x = (np.arange(n) - n // 2) * h
        i0 = int(np.argmin(np.abs(((x - x0 + L / 2) % L) - L / 2)))
        x0g = float(x[i0])
        d = ((x - x0g + L / 2) % L) - L / 2
        depths = np.arange(self.n_depths + 1) * (self.depth / self.n_depths)
        nrec = self.n_depths + 1
        g_sum = np.zeros((nrec, n))
        wmean = np.zeros((samples, nrec))
        m1 = np.zeros((samples, nrec))
        m2 = np.zeros((samples, nrec))
        amp = self.sigma * math.sqrt(self.dt)
        heun = self.reading == "stratonovich"
        k1, k2, tmp = np.empty(n), np.empty(n), np.empty(n)
        for s in range(samples):
            gen = child_generator(root, s)
            w = np.zeros(n)
            g = np.zeros(n)
            g[i0] = 1.0 / h
            g_sum[0] += g
            m1[s, 0] = m2[s, 0] = 0.0
            for j in range(1, nrec):
                noise = _draw_noise(gen, self.steps_per_depth, n, self.n_modes, L, amp)
                _advance(w, g, noise, self.dt, h, self.D0, self.rho, heun, k1, k2, tmp)
                g_sum[j] += g
                wmean[s, j] = w.sum() * h / L
                m1[s, j] = (d * g).sum() * h
                m2[s, j] = (d * d * g).sum() * h
            if progress is not None:
                progress(s + 1, samples)

        self.coords = {
            "depth": (("depth",), depths, _attrs("depth below the free surface (t)")),
            "x": (("x",), x, _attrs("horizontal position (cell centre)")),
        }
        v = {}
        if "response_mean" in obs:
            v["response_mean"] = (("depth", "x"), force * g_sum / samples, _attrs(
                "averaged response to a point force at x0, force * <G(x, t | x0, 0)>",
                x0=x0g, force=force))
        if "response_width" in obs or "diffusion_renormalised" in obs:
            mm1, mm2 = m1.mean(0), m2.mean(0)
            width_t = mm2 - mm1 ** 2
            infl = m2 - 2.0 * mm1 * m1  # per-sample influence of the width (delta method)
            se_t = infl.std(0, ddof=1) / math.sqrt(samples) if samples > 1 \
                else np.full(nrec, np.nan)
            sel = depths >= fit_start * self.depth - 1e-12
            tt = depths[sel]
            c = (tt - tt.mean()) / ((tt - tt.mean()) ** 2).sum()
            slope = float(c @ width_t[sel])
            psi = infl[:, sel] @ c
            slope_se = float(psi.std(ddof=1) / math.sqrt(samples)) if samples > 1 \
                else float("nan")
            if "response_width" in obs:
                v["response_width"] = (("depth",), width_t, _attrs(
                    "variance in x of the averaged response"))
                v["response_width_stderr"] = (("depth",), se_t, _attrs(
                    "standard error of response_width"))
            v["diffusion_renormalised"] = ((), 0.5 * slope, _attrs(
                "renormalised diffusion constant D_R (slope of response_width / 2)",
                fit_start=fit_start,
                prediction_continuum=self.predicted_diffusion("continuum"),
                prediction_scheme=self.predicted_diffusion("scheme"),
                prediction_infinite_box=self.predicted_diffusion("infinite"),
                prediction_notes_literal=self.predicted_diffusion("notes")))
            v["diffusion_renormalised_stderr"] = ((), 0.5 * slope_se, _attrs(
                "standard error of diffusion_renormalised"))
        if "weight_mean" in obs:
            v["weight_mean"] = (("depth",), wmean.mean(0), _attrs(
                "mean weight per unit width (rho * depth)"))
        self.variables = v
        self.attrs = {
            "title": "continuum scalar model (notes eq. liudiff)",
            "source": "glassgrain.statics.continuum.ScalarContinuum",
            "seed_entropy": entropy_string(root),
            "reading": self.reading,
            "scheme": "finite-volume flux form; " + (
                "stochastic Heun (Stratonovich)" if heun else "Euler-Maruyama (Ito)"),
            "noise": "Gaussian, white in depth, flat spectrum |k| < pi/correlation_length",
            "D0": self.D0, "sigma": self.sigma,
            "correlation_length": self.correlation_length, "width": self.width,
            "depth": self.depth, "dx": self.dx, "dt": self.dt, "rho": self.rho,
            "samples": int(samples), "g0": self.g0, "g_dx": self.g_dx,
        }
        return self

    def to_dataset(self):
        """The results as an xarray.Dataset (glassgrain.output.make_dataset)."""
        from glassgrain.output import make_dataset
        return make_dataset(variables=self.variables, coords=self.coords, attrs=self.attrs)


# -- the biased (arching) pile ------------------------------------------------------------------
def pile_profile_analytic(x, t, V0, c, rho=1.0):
    """Eq. (eps): the D0 = 0 weight under a pile of slope 1/c at depth t below the apex.

    ``w = rho |x| / V0`` for ``|x| <= V0 t``, ``w = rho (c t - |x|) / (c - V0)`` for
    ``V0 t <= |x| <= c t``, 0 outside.  Derived by characteristics of eq. (epe) with
    D0 = 0: along ``dx/dt = V0 sign(x)``, ``dw/dt = rho``; characteristics leave the axis
    (where no weight crosses, w = 0) or enter through the free surface ``|x| = c t``
    (w = 0) when ``V0 < c``."""
    a = np.abs(np.asarray(x, dtype=float))
    if V0 > 0:
        inner = rho * a / V0
    else:
        inner = np.zeros_like(a)
    outer = rho * (c * t - a) / (c - V0)
    return np.where(a <= V0 * t, inner, np.where(a <= c * t, outer, 0.0))


def _pile_cell_average(xl, h, n, t, V0, c, rho):
    """Exact cell averages of the piecewise-linear eq. (eps) (split at its kinks)."""
    edges = xl + h * np.arange(n + 1)
    kinks = np.array([-c * t, -V0 * t, 0.0, V0 * t, c * t])
    out = np.empty(n)
    for i in range(n):
        a, b = edges[i], edges[i + 1]
        pts = np.concatenate([[a], kinks[(kinks > a) & (kinks < b)], [b]])
        mids = 0.5 * (pts[1:] + pts[:-1])
        out[i] = (pile_profile_analytic(mids, t, V0, c, rho) * np.diff(pts)).sum() / h
    return out


class ScalarPile:
    """Biased scalar model under a pile, eq. (epe): Edwards' arches and the central dip.

    ``d_t w + d_x[V0 sign(x) w] = rho + D0 d_xx w`` integrated in depth ``t`` from the apex
    (``w = 0``) to the base ``t = height``, with the source ``rho`` where there is material,
    ``|x| <= c t``.  For D0 > 0 the same equation holds on the whole line (zero flux at
    walls far outside the pile), i.e. the notes' "smoothed" solution; weight that diffuses
    past the free surface stays counted.

    Parameters
    ----------
    V0 : float, 0 <= V0 < c
        Mean "velocity" ``<v> = V0 sign(x)`` (the texture of the pile).
    c : float, > 0
        ``1 / tan(phi)``: the pile's slope is ``1/c``, its half-width at depth t is ``c t``.
    D0 : float, >= 0
    height : float, > 0
        Depth of the base below the apex.
    rho : float, > 0
    dx : float, > 0
    half_width : float or None
        Half-width X of the grid; None: ``c height`` plus ``10 sqrt(D0 height)`` plus two
        cells.  Rounded up to whole cells.
    cfl : float in (0, 1]
        ``dt = cfl / (V0 / dx + 2 D0 / dx^2)``, rounded down to divide ``height``.
    """

    def __init__(self, V0, c, D0=0.0, height=10.0, rho=1.0, dx=0.1, half_width=None,
                 cfl=0.5):
        self.c = _positive("c", c)
        self.V0 = _nonnegative("V0", V0)
        if self.V0 >= self.c:
            raise ValueError(f"V0 must be < c = {self.c} (otherwise weight leaves the pile "
                             f"through its free surface), got {V0!r}")
        self.D0 = _nonnegative("D0", D0)
        self.height = _positive("height", height)
        self.rho = _positive("rho", rho)
        self.dx = _positive("dx", dx)
        self.cfl = _positive("cfl", cfl)
        if self.cfl > 1:
            raise ValueError(f"cfl must be <= 1, got {cfl!r}")
        need = self.c * self.height + 10.0 * math.sqrt(self.D0 * self.height) + 2 * self.dx
        if half_width is None:
            hw = need
        else:
            hw = _positive("half_width", half_width)
            if hw < self.c * self.height:
                raise ValueError(f"half_width must be >= c * height = "
                                 f"{self.c * self.height}, got {half_width!r}")
        self.n_half = int(math.ceil(hw / self.dx * (1 - 1e-12)))
        self.half_width = self.n_half * self.dx
        rate = self.V0 / self.dx + 2.0 * self.D0 / self.dx ** 2
        dt = self.cfl / rate if rate > 0 else self.height
        self.nsteps = max(1, int(math.ceil(self.height / dt * (1 - 1e-12))))
        self.dt = self.height / self.nsteps
        self.variables = {}
        self.coords = {}
        self.attrs = {}

    def __repr__(self):
        return (f"ScalarPile(V0={self.V0!r}, c={self.c!r}, D0={self.D0!r}, "
                f"height={self.height!r}, rho={self.rho!r}, dx={self.dx!r})")

    @property
    def pile_weight(self):
        """Weight of the pile above the base: rho * c * height^2 (g = 1)."""
        return self.rho * self.c * self.height ** 2

    def parse_observables(self, observables):
        """Check a request (names, or name -> options with no options); return the names."""
        if isinstance(observables, str):
            observables = (observables,)
        known = ("profile", "profile_analytic", "total_weight")
        for k in observables:
            if k not in known:
                raise ValueError(f"observables: unknown observable {k!r}, allowed {known}")
            if isinstance(observables, dict) and observables[k]:
                raise ValueError(f"observables: {k!r} takes no options, got "
                                 f"{sorted(observables[k])}")
        return tuple(observables)

    def compute(self, observables=("profile",)):
        """Observables: "profile" (w at the base, cell averages), "profile_analytic"
        (eq. (eps) cell averages, the D0 = 0 solution), "total_weight" (sum of w dx)."""
        observables = self.parse_observables(observables)
        n = 2 * self.n_half
        h = self.dx
        xl = -self.half_width
        x = xl + h * (np.arange(n) + 0.5)
        faces = xl + h * np.arange(1, n)  # interior faces; one of them is x = 0
        face_v = self.V0 * np.sign(np.where(np.abs(faces) < 0.5 * h, 0.0, faces))
        w = _pile_integrate(np.zeros(n), face_v, xl, h, self.c, self.rho, self.D0,
                            self.dt, self.nsteps)
        self.coords = {"x": (("x",), x, _attrs("horizontal position from the pile axis"))}
        v = {}
        if "profile" in observables:
            v["profile"] = (("x",), w, _attrs("vertical weight at the base of the pile"))
        if "profile_analytic" in observables:
            v["profile_analytic"] = (("x",), _pile_cell_average(
                xl, h, n, self.height, self.V0, self.c, self.rho), _attrs(
                "D0 = 0 weight at the base, notes eq. (eps), cell averages"))
        if "total_weight" in observables:
            v["total_weight"] = ((), float(w.sum() * h), _attrs(
                "total weight at the base", pile_weight=self.pile_weight))
        self.variables = v
        self.attrs = {
            "title": "biased scalar model under a pile (notes eq. epe)",
            "source": "glassgrain.statics.continuum.ScalarPile",
            "scheme": "finite volume, MUSCL-MC upwind, central diffusion, SSP-RK2, "
                      "exact source",
            "V0": self.V0, "c": self.c, "D0": self.D0, "height": self.height,
            "rho": self.rho, "dx": self.dx, "dt": self.dt,
        }
        self.profile = w
        self.x = x
        return self

    def to_dataset(self):
        """The results as an xarray.Dataset (glassgrain.output.make_dataset)."""
        from glassgrain.output import make_dataset
        return make_dataset(variables=self.variables, coords=self.coords, attrs=self.attrs)
