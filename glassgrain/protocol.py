"""Protocol steps and their compilation into a Schedule of constant-drive segments.

A protocol is a sequence of steps, each stated in the experimenter's words (hold at a
drive, climb a staircase, run a Nowak annealing cycle). ``compile`` flattens it into
*segments*: intervals of constant drive with either a fixed duration or a trigger
("hold until the density reaches 0.62"). Ramps are staircases: the drive is piecewise
constant, which is also what tapping is physically, and the resolution (the number of
stairs) is recorded with the output. Both engines consume the same Schedule, so a scene
means the same thing whichever engine runs it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


class TriggerError(ValueError):
    """A trigger that cannot fire, or did not fire within its max_duration."""


@dataclass(frozen=True)
class Trigger:
    """End a hold when the system mean of ``observable`` reaches ``reaches``.

    The direction (rising or falling) is taken from the value at the start of the hold;
    a hold that has not fired after ``max_duration`` is an error, never a silent switch.
    """

    observable: str
    reaches: float
    max_duration: float = 1.0e12


@dataclass(frozen=True)
class Hold:
    """Constant drive for a ``duration``, or ``until`` a trigger fires."""

    drive: float
    duration: float | None = None
    until: Trigger | None = None
    kind = "hold"

    def segments(self):
        return [(self.drive, self.duration, self.until)]

    def describe(self):
        if self.until is not None:
            t = self.until
            return f"hold at {self.drive:g} until {t.observable} reaches {t.reaches:g}"
        return f"hold at {self.drive:g} for {self.duration:g}"


@dataclass(frozen=True)
class Staircase:
    """Drive from ``start`` to ``stop`` in ``n`` equal stairs, each held ``duration``.

    The stairs are start + (stop - start) * m / (n - 1), m = 0..n-1 (so n = 1 is a hold at
    start); a linear ramp of total length n * duration is this staircase at resolution n.
    """

    start: float
    stop: float
    n: int
    duration: float
    kind = "staircase"

    def drives(self):
        if self.n == 1:
            return np.array([self.start])
        return np.linspace(self.start, self.stop, self.n)

    def segments(self):
        return [(float(d), self.duration, None) for d in self.drives()]

    def describe(self):
        return (f"staircase {self.start:g} -> {self.stop:g} in {self.n} stairs of "
                f"{self.duration:g}")


@dataclass(frozen=True)
class NowakCycle:
    """Annealing cycle (Nowak et al.): a staircase low -> high, then high -> low,
    ``repeats`` times; the top stair is not doubled."""

    low: float
    high: float
    n: int
    duration: float
    repeats: int = 1
    kind = "nowak_cycle"

    def segments(self):
        up = Staircase(self.low, self.high, self.n, self.duration).segments()
        down = up[::-1][1:]
        cycle = up + down
        out = []
        for r in range(self.repeats):
            out.extend(cycle if r == 0 else cycle[1:])
        return out

    def describe(self):
        return (f"nowak cycle {self.low:g} <-> {self.high:g}, {self.n} stairs of "
                f"{self.duration:g}, {self.repeats} time(s)")


@dataclass(frozen=True)
class AmplitudeJump:
    """Josserand's amplitude jump: drive ``prepare`` until a trigger fires (e.g. tap at
    Gamma_a until the density reaches rho_target), then drive ``then`` for ``duration``.
    Sugar over two holds."""

    prepare: float
    until: Trigger
    then: float
    duration: float
    kind = "amplitude_jump"

    def expand(self):
        return [("amplitude jump, prepare", Hold(self.prepare, until=self.until)),
                ("amplitude jump, after", Hold(self.then, duration=self.duration))]


@dataclass(frozen=True)
class Kovacs:
    """Kovacs' memory protocol: (optionally hold at ``T0`` for ``equilibrate``), hold at
    ``T1`` until the observable reaches ``target`` (its equilibrium value at ``T2``, filled
    in by the scene from the family), then hold at ``T2`` for ``duration``. Sugar over
    holds; the drives are the family's (T or Gamma)."""

    T1: float
    T2: float
    observable: str
    target: float
    duration: float
    T0: float | None = None
    equilibrate: float | None = None
    max_duration: float = Trigger.max_duration
    kind = "kovacs"

    def expand(self):
        phases = []
        if self.equilibrate is not None:
            phases.append(("kovacs, equilibrate", Hold(self.T0, duration=self.equilibrate)))
        trigger = Trigger(self.observable, self.target, self.max_duration)
        phases.append(("kovacs, quench", Hold(self.T1, until=trigger)))
        phases.append(("kovacs, memory", Hold(self.T2, duration=self.duration)))
        return phases


def expand(steps):
    """The basic steps (holds, staircases, cycles) of a protocol as (description, step,
    entry) triples, ``entry`` the index of the protocol entry a step came from (sugar
    steps such as ``kovacs`` expand to several labelled holds)."""
    out = []
    for i, s in enumerate(steps):
        parts = s.expand() if hasattr(s, "expand") else [(None, s)]
        for label, step in parts:
            text = step.describe() if label is None else f"{label}: {step.describe()}"
            out.append((text, step, i))
    return out


@dataclass(frozen=True)
class Schedule:
    """Flat arrays describing the protocol as constant-drive segments.

    Attributes
    ----------
    drive : (K,) float
        Drive value in each segment.
    duration : (K,) float
        Segment duration; nan where the segment ends on a trigger.
    step : (K,) int
        Index of the (basic) protocol step the segment belongs to; sugar entries such as
        ``kovacs`` expand into several basic steps.
    entry : (n_steps,) int
        Index of the protocol entry (``protocol[i]`` in the scene) of each basic step.
    trigger_observable : tuple of (str or None), length K
    trigger_target : (K,) float
        Target value of the trigger (nan where none).
    trigger_max_duration : (K,) float
    descriptions : tuple of str
        One line per protocol step (for provenance and progress messages).
    """

    drive: np.ndarray
    duration: np.ndarray
    step: np.ndarray
    trigger_observable: tuple
    trigger_target: np.ndarray
    trigger_max_duration: np.ndarray
    descriptions: tuple
    entry: np.ndarray

    def where(self, k):
        """The scene field path of segment k's protocol entry, for error messages."""
        return f"protocol[{self.entry[self.step[k]]}]"

    @property
    def n_segments(self):
        return len(self.drive)

    @property
    def n_steps(self):
        return len(self.descriptions)

    @property
    def has_triggers(self):
        return any(o is not None for o in self.trigger_observable)

    def fixed_end(self):
        """Total duration when no segment is triggered, else None."""
        return None if self.has_triggers else float(self.duration.sum())

    def longest_end(self):
        """Upper bound on the protocol's end (triggers at their max_duration)."""
        d = np.where(np.isnan(self.duration), self.trigger_max_duration, self.duration)
        return float(d.sum())


def compile(steps):
    """Flatten protocol steps (sugar expanded) into a :class:`Schedule`."""
    basic = expand(steps)
    drive, duration, step, tobs, ttarget, tmax = [], [], [], [], [], []
    for s_index, (_, s, _) in enumerate(basic):
        for d, dur, trig in s.segments():
            drive.append(d)
            duration.append(math.nan if dur is None else dur)
            step.append(s_index)
            tobs.append(None if trig is None else trig.observable)
            ttarget.append(math.nan if trig is None else trig.reaches)
            tmax.append(math.nan if trig is None else trig.max_duration)
    return Schedule(
        drive=np.array(drive, dtype=float),
        duration=np.array(duration, dtype=float),
        step=np.array(step, dtype=np.int64),
        trigger_observable=tuple(tobs),
        trigger_target=np.array(ttarget, dtype=float),
        trigger_max_duration=np.array(tmax, dtype=float),
        descriptions=tuple(text for text, _, _ in basic),
        entry=np.array([i for _, _, i in basic], dtype=np.int64),
    )
