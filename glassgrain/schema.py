"""Declarative parameters and the one validation vocabulary.

A model's parameters (and a run's options, and an observable's options) are a frozen
dataclass whose fields are declared with :func:`param`: a type (number, integer, choice,
...), bounds and a one-line doc. Two routines use the declarations:

- :func:`check` validates an instance (call it from ``__post_init__``), so a parameter
  object built in Python is held to the same rules as one read from a scene file; a bad
  value raises :class:`~glassgrain.errors.FieldError` carrying the field's name;
- :func:`build` reads a TOML table into an instance: unknown keys (with a "did you mean"),
  missing keys, nested tagged tables (``q = { law = "flat" }``), and it prefixes every
  FieldError with the table's path, so errors name ``model.q.alpha``, never a guess.

:class:`Fields` is checked access to one TOML table for the parts of a scene that are not
a dataclass (the protocol steps); it uses the same value checks.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import MISSING, dataclass

import numpy as np

from .errors import FieldError, SceneError

# Magnitudes the engines handle: beyond these, rates exp(+-A/phi), exp(E/T) and grids
# overflow or take forever, so a value asking for them is refused.
MAGNITUDE = (1e-100, 1e100)
# Largest counts (stairs, output times, bins, ...): memory and run time stay bounded.
MAX_COUNT = 10**6

TYPES = ("number", "integer", "choice", "string", "bool", "numbers", "integers", "spacing",
         "union")


@dataclass(frozen=True)
class Param:
    """The declaration of one parameter (see :func:`param`)."""

    doc: str
    type: str = "number"
    low: float | None = None
    high: float | None = None
    low_open: bool = True       # low is excluded (x > low) unless False (x >= low)
    choices: tuple = ()
    key: str | None = None      # the TOML key, where it differs from the field name
    union: tuple = ()           # type "union": the dataclasses a tagged table may name
    tag: str = "kind"           # type "union": the key naming the member
    axis: bool = False          # the value fixes the length of an output axis
    used_by: tuple = ()         # run options: the engines that use it (empty: all)

    def __post_init__(self):
        if self.type not in TYPES:
            raise TypeError(f"unknown parameter type {self.type!r}")


def param(default=MISSING, **declaration):
    """A dataclass field declared as a parameter: ``Tg: float = param(1.0, doc=..., low=0)``.

    ``default`` may be omitted (a required key). Lists are given as tuples.
    """
    return dataclasses.field(default=default, metadata={"param": Param(**declaration)})


def params_of(cls):
    """The declared fields of a dataclass (class or instance): [(field, Param)]."""
    return [(f, f.metadata["param"]) for f in dataclasses.fields(cls) if "param" in
            f.metadata]


def toml_key(f, p):
    return p.key or f.name


def union_member(p, tag_value):
    for cls in p.union:
        if cls.TAG == tag_value:
            return cls
    return None


# -- value checks (the vocabulary) -----------------------------------------------------

def typename(v):
    return {bool: "boolean", int: "integer", float: "number", str: "string", list: "array",
            tuple: "array", dict: "table"}.get(type(v), type(v).__name__)


def quoted(names):
    return ", ".join(f'"{n}"' for n in names)


def suggest(word, allowed):
    close = difflib.get_close_matches(str(word), [str(a) for a in allowed], n=1)
    return f' (did you mean "{close[0]}"?)' if close else ""


def is_integer(v):
    """An int that is not a bool (TOML and Python both let True pass as 1)."""
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def is_number(v):
    return is_integer(v) or (isinstance(v, (float, np.floating)))


def number(v, low=None, high=None, low_open=True):
    """A finite float of a supported magnitude within the bounds; else ValueError."""
    if not is_number(v):
        raise ValueError(f"must be a number, got {typename(v)} {v!r}")
    if is_integer(v) and abs(int(v)) > MAGNITUDE[1]:
        raise ValueError(f"must be a number of magnitude {MAGNITUDE[0]:g} to "
                         f"{MAGNITUDE[1]:g}, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"must be a finite number, got {v!r}")
    if v != 0 and not MAGNITUDE[0] <= abs(v) <= MAGNITUDE[1]:
        raise ValueError(f"must be 0 or of magnitude {MAGNITUDE[0]:g} to {MAGNITUDE[1]:g}, "
                         f"got {v!r}")
    if low is not None and (v <= low if low_open else v < low):
        raise ValueError(f"must be {'>' if low_open else '>='} {low:g}, got {v:g}")
    if high is not None and v > high:
        raise ValueError(f"must be <= {high:g}, got {v:g}")
    return v


def integer(v, low=None, high=MAX_COUNT):
    if not is_integer(v):
        raise ValueError(f"must be an integer, got {typename(v)} {v!r}")
    v = int(v)
    if low is not None and v < low:
        raise ValueError(f"must be >= {low:g}, got {v}")
    if high is not None and v > high:
        raise ValueError(f"must be <= {high:g}, got {v}")
    return v


def choice(v, allowed):
    if not isinstance(v, str):
        raise ValueError(f"must be one of {quoted(allowed)}, got {typename(v)} {v!r}")
    if v not in allowed:
        raise ValueError(f"must be one of {quoted(allowed)}, got {v!r}" + suggest(v, allowed))
    return v


def spacing(raw, low=0.0, low_open=False):
    """Times or lags given as ``{log = [a, b, n]}``, ``{linear = [a, b, n]}``,
    ``{values = [...]}`` or a plain array: a strictly increasing tuple of floats.
    Raises FieldError naming the sub-key (``log``, ``values[2]``)."""
    if isinstance(raw, (list, tuple)):
        raw = {"values": list(raw)}
    if not isinstance(raw, dict):
        raise FieldError("", f"must be an array or a table {{ log = [first, last, n] }}, got "
                             f"{typename(raw)} {raw!r}")
    given = [k for k in ("log", "linear", "values") if k in raw]
    unknown = [k for k in raw if k not in ("log", "linear", "values")]
    if unknown:
        raise FieldError(str(unknown[0]), 'unknown key; allowed here: "log", "linear", '
                                          '"values"' + suggest(unknown[0], ("log", "linear",
                                                                            "values")))
    if len(given) != 1:
        raise FieldError("log", "give exactly one of log = [first, last, n], linear = "
                                "[first, last, n] or values = [...]")
    kind = given[0]
    spec = raw[kind]
    if not isinstance(spec, (list, tuple)) or not spec:
        raise FieldError(kind, "must be a non-empty array")

    def num(i, lo, lo_open):
        try:
            return number(spec[i], lo, None, lo_open)
        except ValueError as e:
            raise FieldError(f"{kind}[{i}]", str(e)) from None

    if kind == "values":
        if len(spec) > MAX_COUNT:
            raise FieldError(kind, f"at most {MAX_COUNT} values")
        vals = np.array([num(i, low, low_open) for i in range(len(spec))])
    else:
        if len(spec) != 3 or not is_integer(spec[2]) or not 1 <= spec[2] <= MAX_COUNT:
            raise FieldError(kind, f"must be [first, last, n] with an integer n from 1 to "
                                   f"{MAX_COUNT}")
        a = num(0, 0.0 if kind == "log" else low, True if kind == "log" else low_open)
        b = num(1, a, False)
        vals = np.geomspace(a, b, spec[2]) if kind == "log" else np.linspace(a, b, spec[2])
    if np.any(np.diff(vals) <= 0):
        raise FieldError(kind, "must be strictly increasing")
    return tuple(float(v) for v in vals)


def value(p, v):
    """Check (and normalise) one value against its declaration; ValueError or FieldError
    (the latter naming a sub-key) when it does not fit."""
    t = p.type
    if t == "number":
        return number(v, p.low, p.high, p.low_open)
    if t == "integer":
        return integer(v, p.low, MAX_COUNT if p.high is None else p.high)
    if t == "choice":
        return choice(v, p.choices)
    if t == "string":
        if not isinstance(v, str):
            raise ValueError(f"must be a string, got {typename(v)} {v!r}")
        return v
    if t == "bool":
        if not isinstance(v, (bool, np.bool_)):
            raise ValueError(f"must be true or false, got {typename(v)} {v!r}")
        return bool(v)
    if t in ("numbers", "integers"):
        items = [v] if is_number(v) else v
        if not isinstance(items, (list, tuple)) or not items:
            raise ValueError(f"must be a non-empty array of {t}, got {typename(v)} {v!r}")
        if len(items) > MAX_COUNT:
            raise ValueError(f"must have at most {MAX_COUNT} entries")
        out = []
        for i, x in enumerate(items):
            try:
                out.append(number(x, p.low, p.high, p.low_open) if t == "numbers" else
                           integer(x, p.low, MAX_COUNT if p.high is None else p.high))
            except ValueError as e:
                raise FieldError(f"[{i}]", str(e)) from None
        return tuple(out)
    if t == "spacing":
        return spacing(v, 0.0 if p.low is None else p.low, p.low_open)
    if t == "union":
        if not any(isinstance(v, cls) for cls in p.union):
            names = ", ".join(cls.__name__ for cls in p.union)
            raise ValueError(f"must be one of {names}, got {v!r}")
        return v
    raise TypeError(t)


def _join(field, sub):
    if not sub:
        return field
    return f"{field}{sub}" if sub.startswith("[") else f"{field}.{sub}"


def check(obj):
    """Validate and normalise every declared field of a (frozen) dataclass instance.

    Raises
    ------
    FieldError
        Naming the field (and a sub-key: ``times.log``, ``orders[1]``).
    """
    for f, p in params_of(obj):
        v = getattr(obj, f.name)
        if v is None and f.default is None:
            continue
        try:
            object.__setattr__(obj, f.name, value(p, v))
        except FieldError as e:
            raise FieldError(_join(f.name, e.field), e.message) from None
        except ValueError as e:
            raise FieldError(f.name, str(e)) from None


# -- reading TOML tables ---------------------------------------------------------------

class Fields:
    """Checked access to one TOML table; unknown keys are reported at :meth:`done`.

    Every failure is a SceneError naming ``source`` and ``path.key``.
    """

    def __init__(self, data, path, source):
        if not isinstance(data, dict):
            raise SceneError(source, path, f"must be a table, got {typename(data)}")
        self.data, self.path, self.source, self.used = data, path, source, set()

    def where(self, key):
        key = str(key)
        if not self.path:
            return key
        return f"{self.path}{key}" if key.startswith("[") else f"{self.path}.{key}"

    def fail(self, key, message):
        raise SceneError(self.source, self.where(key) if key else self.path, message)

    def has(self, key):
        return key in self.data

    def raw(self, key, default=MISSING):
        self.used.add(key)
        if key not in self.data:
            if default is MISSING:
                self.missing(key)
            return default
        return self.data[key]

    def sub(self, key, default=MISSING):
        """The nested table at ``key`` as Fields."""
        return Fields(self.raw(key, default), self.where(key), self.source)

    def missing(self, *keys, message="is required"):
        """Fail on a missing key, blaming a misspelling of it where one is present."""
        for key in keys:
            for k in difflib.get_close_matches(key, [str(k) for k in self.data], n=1):
                if k not in keys and k not in self.used:
                    self.fail(k, f'unknown key (did you mean "{key}"?)')
        self.fail(keys[0], message)

    def get(self, key, declaration, default=MISSING):
        """The value at ``key`` checked against a :class:`Param` (or the default)."""
        v = self.raw(key, default)
        if v is default and default is not MISSING:
            return v
        try:
            return value(declaration, v)
        except FieldError as e:
            self.fail(_join(key, e.field), e.message)
        except ValueError as e:
            self.fail(key, str(e))

    def number(self, key, default=MISSING, low=None, low_open=True, high=None):
        return self.get(key, Param("", "number", low, high, low_open), default)

    def integer(self, key, default=MISSING, low=None, high=MAX_COUNT):
        return self.get(key, Param("", "integer", low, high), default)

    def choice(self, key, allowed, default=MISSING):
        return self.get(key, Param("", "choice", choices=tuple(allowed)), default)

    def string(self, key, default=MISSING):
        return self.get(key, Param("", "string"), default)

    def done(self, allowed=None):
        unknown = [k for k in self.data if k not in self.used]
        if unknown:
            k = unknown[0]
            allowed = sorted(self.used) if allowed is None else list(allowed)
            self.fail(k, f"unknown key; allowed here: {quoted(allowed) or 'none'}"
                      + suggest(k, allowed))


def build(cls, fields, exclude=(), context=None):
    """An instance of the parameter dataclass ``cls`` from the TOML table ``fields``.

    Parameters
    ----------
    cls : dataclass with :func:`param` fields
    fields : Fields
        The table; keys in ``exclude`` (e.g. ``kind``) are read by the caller.
    context : optional
        Passed to ``cls.resolve(context)`` when the class defines it (options whose
        defaults or bounds depend on the model, e.g. a default range of bins).

    Raises
    ------
    SceneError
        Naming the file and the field path of the offending key.
    """
    values, keys = {}, {}
    for f, p in params_of(cls):
        key = toml_key(f, p)
        keys[f.name] = key
        if not fields.has(key):
            if f.default is MISSING and f.default_factory is MISSING:
                fields.missing(key)
            fields.used.add(key)
            continue
        raw = fields.raw(key)
        if p.type == "union":
            sub = Fields(raw, fields.where(key), fields.source)
            tags = [c.TAG for c in p.union]
            member = union_member(p, sub.choice(p.tag, tags))
            values[f.name] = build(member, sub, exclude=(p.tag,), context=context)
        else:
            values[f.name] = raw
    fields.used.update(exclude)
    fields.done([*exclude, *keys.values()])
    try:
        obj = cls(**values)
        if context is not None and hasattr(obj, "resolve"):
            obj = obj.resolve(context)
        return obj
    except FieldError as e:
        head, _, rest = e.field.partition(".")
        name, bracket, index = head.partition("[")
        key = keys.get(name, name) + (bracket + index)
        fields.fail(_join(key, rest) if rest else key, e.message)
