"""A toy model registered from the test suite: the driven two-state telegraph process.

N independent units flip 0 -> 1 at rate ``k_on * h`` and 1 -> 0 at rate ``k_off``; the
drive is the field ``h``. The occupation p(t) = <state> obeys dp/dt = k_on h (1 - p) -
k_off p, so within a segment of constant h it relaxes exponentially,

    p(t0 + s) = p_eq + (p(t0) - p_eq) exp(-(k_on h + k_off) s),   p_eq = k_on h / (k_on h + k_off),

which the ``exact`` engine evaluates. The ``sampled`` engine draws each unit's state at
the output times from the same two-state transition probabilities (a Markov chain over
the output and segment times), so its replica mean is an unbiased estimate of p(t) with
binomial variance p(1-p)/N at each time.

Nothing in the package knows this model: it reaches the scene, engine, output, plot and
sweep layers only through :func:`glassgrain.registry.register`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure

from glassgrain import registry, schema
from glassgrain.output import Result
from glassgrain.protocol import Drive, expand
from glassgrain.schema import param

KIND = "telegraph"


@dataclass(frozen=True)
class Telegraph:
    k_on: float = param(1.0, doc="flip-up rate per unit field", low=0.0)
    k_off: float = param(1.0, doc="flip-down rate", low=0.0)

    def __post_init__(self):
        schema.check(self)

    def p_eq(self, h):
        return self.k_on * h / (self.k_on * h + self.k_off)


@dataclass(frozen=True)
class Options:
    units: int = param(1000, type="integer", low=1, doc="units per system")
    replicas: int = param(1, type="integer", low=1, axis=True, doc="systems")

    def __post_init__(self):
        schema.check(self)


class FieldDrive(Drive):
    name = "h"
    owner = "telegraph model"

    def __init__(self, model):
        self.model = model

    def check(self, value):
        if not value > 0:
            raise ValueError(f"h must be > 0, got {value!r}")

    def trigger_observables(self):
        return ("occupation",)

    def reachable(self, observable):
        return 0.0, 1.0

    def equilibrium(self, observable, drive):
        return self.model.p_eq(drive)


@dataclass(frozen=True)
class Empty:
    """Every unit starts in state 0."""

    def start(self, observable):
        return 0.0


def parse_initial(f, model, drive):
    f.choice("state", ("empty",), "empty")
    f.done(["state"])
    return Empty()


def _checkpoints(scene):
    """(times, h) of every segment boundary and output time, in order."""
    sched = scene.schedule
    if sched.has_triggers:
        raise ValueError("the telegraph toy model takes fixed-duration steps only")
    bounds = np.concatenate([[0.0], np.cumsum(sched.duration)])
    origin = bounds[np.searchsorted(sched.step, scene.save.from_step)]
    return bounds, origin + scene.save.time_array


def exact_occupation(model, schedule, bounds, times):
    """p(t) at ``times`` by the piecewise exponential relaxation (module docstring)."""
    out = np.empty(times.size)
    for j, t in enumerate(times):
        p = 0.0
        for k, h in enumerate(schedule.drive):
            a, b = bounds[k], min(bounds[k + 1], t)
            if b <= a:
                break
            eq, rate = model.p_eq(h), model.k_on * h + model.k_off
            p = eq + (p - eq) * np.exp(-rate * (b - a))
        out[j] = p
    return out


def run_exact(scene, root, progress=None, checkpoint=None):
    bounds, times = _checkpoints(scene)
    p = exact_occupation(scene.model, scene.schedule, bounds, times)
    return _result(scene, p, ())


def run_sampled(scene, root, progress=None, checkpoint=None):
    from glassgrain import rng as rng_mod
    bounds, times = _checkpoints(scene)
    model, sched, opts = scene.model, scene.schedule, scene.run.options
    stops = np.unique(np.concatenate([bounds, times]))
    means = []
    for rep in range(opts.replicas):
        gen = rng_mod.child_generator(root, rep)
        state = np.zeros(opts.units, dtype=bool)
        at = {}
        for a, b in zip(stops[:-1], stops[1:]):
            k = min(np.searchsorted(bounds, a, side="right") - 1, sched.n_segments - 1)
            h = sched.drive[k]
            eq, rate = model.p_eq(h), model.k_on * h + model.k_off
            decay = np.exp(-rate * (b - a))
            p_up = np.where(state, eq + (1 - eq) * decay, eq * (1 - decay))
            state = gen.random(opts.units) < p_up
            at[b] = state.mean()
        at[0.0] = 0.0
        means.append([at[t] for t in times])
    return _result(scene, np.array(means), ("replica",))


def _result(scene, p, lead):
    variables = {"occupation": (lead + ("time",), p, {"long_name": "mean occupation",
                                                       "units": "1"})}
    if "occupation_spread" in scene.save:
        variables["occupation_spread"] = (("time",), p.std(axis=0, ddof=1),
                                          {"long_name": "replica spread", "units": "1"})
    coords = {"time": (("time",), scene.save.time_array, {"long_name": "time",
                                                          "units": "1"})}
    if lead:
        coords["replica"] = (("replica",), np.arange(p.shape[0]), {"units": "1"})
    steps = " ".join(s.kind for _, s, _ in expand(scene.protocol))
    return Result(variables, coords, {"telegraph_steps": steps})


def occupation_figure(items):
    fig = Figure(figsize=(5, 3.5))
    ax = fig.subplots()
    for ds, name in items:
        y = np.atleast_2d(ds["occupation"].values)
        ax.plot(ds["time"].values, y.mean(axis=0), label=name)
    ax.set_xlabel("time")
    ax.set_ylabel("occupation")
    ax.legend()
    return fig


EXAMPLE = """\
[scene]
name = "telegraph-example"

[model]
kind = "telegraph"
k_on = 2.0
k_off = 1.0

[[protocol]]
kind = "hold"
h = 0.5
duration = 1.0

[[protocol]]
kind = "staircase"
from = 1.0
to = 3.0
n = 3
duration = 0.5

[run]
units = 4000
replicas = 3
seed = 5
times = { linear = [0.1, 2.5, 13] }
observables = ["occupation"]
"""

SPEC = registry.ModelSpec(
    kind=KIND,
    doc="driven two-state telegraph process (test-suite toy model)",
    params=Telegraph,
    drive=FieldDrive,
    initial=parse_initial,
    run_options=Options,
    observables=lambda model: {
        "occupation": registry.ObservableSpec("occupation", "mean", "mean occupation"),
        "occupation_spread": registry.ObservableSpec(
            "occupation_spread", "fluctuation", "replica-to-replica spread")},
    engines=(
        registry.EngineSpec("exact", "telegraph:run_exact", "relaxation formula",
                            random=False),
        registry.EngineSpec("sampled", "telegraph:run_sampled", "Markov-chain sampling",
                            kinds=("mean", "fluctuation")),
    ),
    figures=(registry.FigureSpec("occupation", "telegraph:occupation_figure",
                                 "occupation against time"),),
    figure_for=lambda ds: "occupation",
    example=EXAMPLE,
)
