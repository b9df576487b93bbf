"""Registry of observables: what each one is, what it needs from an engine.

A scene lists the observables it wants; engines accumulate only what is asked for
(histogram counts and two-time correlations cost per-subsystem work, means do not).

- family means (``energy``; ``free_volume``, ``density``): affine in <x>, see trap.py;
- ``hops``: cumulative hops per subsystem; ``activity``: hops per subsystem per unit time
  over each output interval (the first interval starts at t = 0);
- ``histogram``: fraction of subsystems with the state in each bin at the output times;
- ``correlation``: Pi(t_w + lag, t_w), the fraction of subsystems that have not hopped
  in (t_w, t_w + lag] (notes, "Granular dynamics and the trap model": aging).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# What an observable is, which decides whether the master equation can compute it
# (engine = "auto"): an ensemble "mean" or a "distribution" it can; a "fluctuation"
# (a spread across replicas) only the stochastic engine gives. Family means are "mean".
KIND = {"hops": "mean", "activity": "mean", "histogram": "distribution",
        "correlation": "mean"}


@dataclass(frozen=True)
class ObservableRequest:
    """One requested observable. ``edges`` for histograms (in the state variable);
    ``t_w`` and ``lags`` for correlations."""

    name: str
    edges: tuple = ()
    t_w: tuple = ()
    lags: tuple = ()


def known_names(family):
    return tuple(family.mean_observables()) + tuple(KIND)


def kind(name):
    return KIND.get(name, "mean")


def find(requests, name):
    for r in requests:
        if r.name == name:
            return r
    return None


def to_variables(family, requests, times, sol, replica_dim, from_start=True):
    """Map an engine solution onto Dataset variables: name -> (dims, values, attrs).

    ``sol`` has mean_state, hops, histogram and correlation with a leading replica axis
    when ``replica_dim`` is set; ``from_start`` is False when the times count from a
    later protocol step.
    """
    lead = ("replica",) if replica_dim else ()
    out = {}
    means = family.mean_observables()
    for r in requests:
        if r.name in means:
            m = means[r.name]
            out[r.name] = (lead + ("time",), m.from_state_mean(sol.mean_state),
                           {"long_name": m.long_name, "units": m.units})
        elif r.name == "hops":
            out["hops"] = (lead + ("time",), sol.hops,
                           {"long_name": "cumulative hops per subsystem", "units": "1"})
        elif r.name == "activity":
            out["activity"] = (lead + ("time",), activity(times, sol.hops, from_start),
                               {"long_name": "hops per subsystem per unit time over the "
                                             "preceding output interval", "units": "1"})
        elif r.name == "histogram":
            out["histogram"] = (lead + ("time", "bin"), sol.histogram,
                                {"long_name": f"fraction of subsystems per bin of "
                                              f"{family.state_long_name} {family.state}",
                                 "units": "1"})
        elif r.name == "correlation":
            out["correlation"] = (lead + ("t_w", "lag"), sol.correlation,
                                  {"long_name": "Pi(t_w + lag, t_w): fraction of subsystems "
                                                "with no hop in (t_w, t_w + lag]",
                                   "units": "1"})
    return out


def activity(times, hops, from_start=True):
    """Hops per subsystem per unit time over (t_{j-1}, t_j], with t_{-1} = 0 when the
    times count from the protocol's start (hops are 0 there); otherwise the first
    interval has no start value and is nan."""
    t = np.asarray(times, dtype=float)
    prev_t = np.concatenate([[0.0], t[:-1]])
    h = np.asarray(hops, dtype=float)
    first = np.zeros(h.shape[:-1] + (1,)) if from_start else np.full(h.shape[:-1] + (1,),
                                                                      np.nan)
    prev_h = np.concatenate([first, h[..., :-1]], axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(t > prev_t, (h - prev_h) / (t - prev_t), np.nan)
