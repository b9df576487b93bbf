"""What a run saves: output times, their origin and the observables, as one value.

In the spirit of diffrax's ``SaveAt``: the scene's ``[run]`` section becomes one
:class:`SaveAt`, handed unchanged to whichever engine runs, instead of loose per-observable
arguments. Each requested observable is a :class:`Request` holding its validated options
(a dataclass of the model's observable spec, or None).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Request:
    """One requested observable and its options (None when it takes none)."""

    name: str
    options: object = None


@dataclass(frozen=True)
class SaveAt:
    """Output request.

    Attributes
    ----------
    times : tuple of float
        Output times (empty for a model without time), counted from the start of basic
        protocol step ``from_step`` (0: the protocol's start).
    from_step : int
    observables : tuple of Request
    """

    times: tuple = ()
    from_step: int = 0
    observables: tuple = ()

    @classmethod
    def of(cls, save, **observables):
        """A SaveAt from an existing one, or from output times alone plus
        ``name=options`` requests (a convenience for callers of the engines)."""
        if isinstance(save, SaveAt):
            if observables:
                raise TypeError("SaveAt.of: give the observables inside the SaveAt, or "
                                "output times and observables")
            return save
        times = tuple(float(t) for t in np.atleast_1d(np.asarray(save, dtype=float)))
        return cls(times, 0, tuple(Request(k, v) for k, v in observables.items()))

    @property
    def names(self):
        return tuple(r.name for r in self.observables)

    def __contains__(self, name):
        return name in self.names

    def options(self, name):
        """The options of a requested observable, None when it is not requested.

        Raises
        ------
        ValueError
            The observable is requested without options (an engine cannot guess them).
        """
        for r in self.observables:
            if r.name == name:
                if r.options is None:
                    raise ValueError(f"the {name} request needs its options (e.g. "
                                     f"Request({name!r}, <options dataclass>))")
                return r.options
        return None

    @property
    def time_array(self):
        return np.array(self.times, dtype=float)
