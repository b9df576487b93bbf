"""The numba kernels of the continuum scalar model and of the pile (arrays in, arrays out).

The drivers are :meth:`glassgrain.statics.continuum.ScalarContinuum.compute` and
:meth:`glassgrain.statics.continuum.ScalarPile.compute`, which import this module only
when they run (so that reading a scene, ``glassgrain check``, never loads numba). The
schemes are described in :mod:`glassgrain.statics.continuum`.
"""

from __future__ import annotations

import numba
import numpy as np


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
def advance(w, g, noise, dt, dx, D0, rho, heun, k1, k2, tmp):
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
def pile_integrate(w, face_v, xl, h, c, rho, D0, dt, nsteps):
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
