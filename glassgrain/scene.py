"""Scene files: TOML in, frozen dataclasses out, validated here and nowhere else.

A scene states one experiment: the model (a trap family and its parameters), the
initial state, the protocol (a list of steps), how to run it and where to write it.
Every error names the file, the field path (``protocol[1].T``) and what is allowed.
"""

from __future__ import annotations

import copy
import difflib
import inspect
import math
import tomllib
from dataclasses import dataclass, field

import numpy as np

from . import observables as obs_registry
from .dynamics.trap import FAMILIES
from .observables import ObservableRequest
from .protocol import AmplitudeJump, Hold, Kovacs, NowakCycle, Staircase, Trigger, compile, expand

ENGINES = ("stochastic", "master", "auto")

# Magnitudes the engines handle: beyond these, rates exp(+-A/phi), exp(E/T) and grids
# overflow or take forever, so a scene asking for them is rejected here.
MAGNITUDE = (1e-100, 1e100)
# Largest counts (stairs, output times, bins, ...): memory and run time stay bounded.
MAX_COUNT = 10**6
_REQUIRED = object()


class SceneError(ValueError):
    """A scene that cannot be run: names the file, the field path and what is allowed."""

    def __init__(self, source, path, message):
        self.source, self.path, self.message = source, path, message
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{path}: {message}" if path else f"{where}{message}")


@dataclass(frozen=True)
class Initial:
    """``state`` is "prior" (fresh draws from P0) or "equilibrium" at ``drive``."""

    state: str = "prior"
    drive: float | None = None


@dataclass(frozen=True)
class RunSpec:
    engine: str
    subsystems: int
    replicas: int
    seed: int | None
    times: tuple
    observables: tuple
    trigger_rtol: float
    accuracy: float
    times_from_step: int = 0   # output times count from the start of this protocol step


@dataclass(frozen=True)
class Scene:
    name: str
    title: str
    family: object
    initial: Initial
    protocol: tuple
    run: RunSpec
    output_path: str
    source: str = ""
    table: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def schedule(self):
        return compile(self.protocol)

    def to_toml(self):
        """The scene as TOML text (what was validated, overrides included)."""
        return dump_toml(self.table)

    def with_overrides(self, overrides):
        """A new Scene with dotted-key overrides applied, e.g. {"model.Tg": 0.8,
        "protocol[1].T": 1.5}; validated like a file."""
        table = copy.deepcopy(self.table)
        for key, value in overrides.items():
            set_dotted(table, key, value, self.source)
        return from_table(table, self.source)


# -- reading --------------------------------------------------------------------------

def load_scene(path, overrides=None):
    """Read and validate a scene file. ``overrides`` maps dotted keys to values."""
    source = str(path)
    try:
        with open(path, "rb") as f:
            text = f.read().decode("utf-8")
    except FileNotFoundError:
        raise SceneError(source, "", "no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise SceneError(source, "", f"cannot read: {e}") from None
    return loads_scene(text, source, overrides)


def loads_scene(text, source="<string>", overrides=None):
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(source, "", f"not valid TOML: {e}") from None
    for key, value in (overrides or {}).items():
        set_dotted(table, key, value, source)
    return from_table(table, source)


def parse_value(text):
    """A --set value: a TOML value if it parses as one (1.5, [1, 2], "x"), else a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def set_dotted(table, key, value, source=""):
    """Set ``a.b[2].c`` in a nested table, creating tables where missing."""
    parts = []
    for piece in key.split("."):
        name, _, rest = piece.partition("[")
        if name:
            parts.append(name)
        while rest:
            idx, _, rest = rest.partition("]")
            if not idx.isdigit():
                raise SceneError(source, key, "an index must be a non-negative integer")
            parts.append(int(idx))
            rest = rest.lstrip("[")
    if not parts:
        raise SceneError(source, key, "empty key")
    node = table
    for p, nxt in zip(parts[:-1], parts[1:]):
        if isinstance(p, int):
            if not isinstance(node, list) or p >= len(node):
                raise SceneError(source, key, f"no element {p} to set")
            node = node[p]
        else:
            if not isinstance(node, dict):
                raise SceneError(source, key, f"{p} is not inside a table")
            node = node.setdefault(p, [] if isinstance(nxt, int) else {})
    last = parts[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise SceneError(source, key, f"no element {last} to set")
    elif not isinstance(node, dict):
        raise SceneError(source, key, "not inside a table")
    node[last] = value


class _Fields:
    """Checked access to one TOML table; unknown keys are reported at ``done``."""

    def __init__(self, data, path, source):
        if not isinstance(data, dict):
            raise SceneError(source, path, f"must be a table, got {_typename(data)}")
        self.data, self.path, self.source, self.used = data, path, source, set()

    def where(self, key):
        return f"{self.path}.{key}" if self.path else key

    def fail(self, key, message):
        raise SceneError(self.source, self.where(key), message)

    def has(self, key):
        return key in self.data

    def raw(self, key, default=_REQUIRED):
        self.used.add(key)
        if key not in self.data:
            if default is _REQUIRED:
                self.missing(key)
            return default
        return self.data[key]

    def missing(self, *keys, message="is required"):
        """Fail on a missing key, blaming a misspelling of it where one is present."""
        for key in keys:
            for k in difflib.get_close_matches(key, [str(k) for k in self.data], n=1):
                if k not in keys:
                    self.fail(k, f'unknown key (did you mean "{key}"?)')
        self.fail(keys[0], message)

    def number(self, key, default=_REQUIRED, low=None, low_open=True, high=None):
        v = self.raw(key, default)
        if v is default and default is not _REQUIRED:
            return v
        return _check_number(v, self, key, low, low_open, high)

    def integer(self, key, default=_REQUIRED, low=None, high=MAX_COUNT):
        v = self.raw(key, default)
        if v is default and default is not _REQUIRED:
            return v
        if not isinstance(v, int) or isinstance(v, bool):
            self.fail(key, f"must be an integer, got {_typename(v)} {v!r}")
        if low is not None and v < low:
            self.fail(key, f"must be >= {low}, got {v}")
        if high is not None and v > high:
            self.fail(key, f"must be <= {high}, got {v}")
        return v

    def choice(self, key, allowed, default=_REQUIRED):
        v = self.raw(key, default)
        if not isinstance(v, str):
            self.fail(key, f"must be one of {_quoted(allowed)}, got {_typename(v)} {v!r}")
        if v not in allowed:
            self.fail(key, f"must be one of {_quoted(allowed)}, got {v!r}"
                      + _suggest(v, allowed))
        return v

    def string(self, key, default=_REQUIRED):
        v = self.raw(key, default)
        if not isinstance(v, str):
            self.fail(key, f"must be a string, got {_typename(v)} {v!r}")
        return v

    def done(self, allowed_hint=None):
        unknown = [k for k in self.data if k not in self.used]
        if unknown:
            k = unknown[0]
            allowed = allowed_hint if allowed_hint is not None else sorted(self.used)
            self.fail(k, f"unknown key; allowed here: {_quoted(allowed)}"
                      + _suggest(k, allowed))


def _check_number(v, fields, key, low=None, low_open=True, high=None):
    if not isinstance(v, (int, float)) or isinstance(v, bool):
        fields.fail(key, f"must be a number, got {_typename(v)} {v!r}")
    if isinstance(v, int) and abs(v) > MAGNITUDE[1]:
        fields.fail(key, f"must be a number of magnitude {MAGNITUDE[0]:g} to "
                         f"{MAGNITUDE[1]:g}, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        fields.fail(key, f"must be a finite number, got {v!r}")
    if v != 0 and not MAGNITUDE[0] <= abs(v) <= MAGNITUDE[1]:
        fields.fail(key, f"must be 0 or of magnitude {MAGNITUDE[0]:g} to {MAGNITUDE[1]:g}, "
                         f"got {v!r}")
    if low is not None and (v <= low if low_open else v < low):
        fields.fail(key, f"must be {'>' if low_open else '>='} {low:g}, got {v:g}")
    if high is not None and v > high:
        fields.fail(key, f"must be <= {high:g}, got {v:g}")
    return v


def _typename(v):
    return {bool: "boolean", int: "integer", float: "number", str: "string", list: "array",
            dict: "table"}.get(type(v), type(v).__name__)


def _quoted(names):
    return ", ".join(f'"{n}"' for n in names)


def _suggest(word, allowed):
    close = difflib.get_close_matches(str(word), [str(a) for a in allowed], n=1)
    return f' (did you mean "{close[0]}"?)' if close else ""


@dataclass(frozen=True)
class StaticsScene:
    """A statics scene: a compute object (q-model, continuum model, pile) and its run.

    ``model`` is the configured compute object (validated at load); ``observables`` maps
    names to option tables, checked by the model's ``parse_observables``.
    """

    name: str
    title: str
    kind: str
    model: object = field(compare=False)    # compared through the table it came from
    samples: int = 1
    seed: int | None = None
    observables: dict = field(default_factory=dict, compare=False)
    output_path: str = ""
    source: str = field(default="", compare=False)
    table: dict = field(default_factory=dict, repr=False)

    def to_toml(self):
        return dump_toml(self.table)

    def with_overrides(self, overrides):
        table = copy.deepcopy(self.table)
        for key, value in overrides.items():
            set_dotted(table, key, value, self.source)
        return from_table(table, self.source)


def _statics_models():
    from .statics.continuum import ScalarContinuum, ScalarPile
    from .statics.qmodel import QModel
    return {"qmodel": QModel, "scalar_continuum": ScalarContinuum, "scalar_pile": ScalarPile}


MODEL_KINDS = ("trap", "qmodel", "scalar_continuum", "scalar_pile")


def _parse_statics(top, kind, source):
    """[model] keys are the compute object's parameters; ``q = { law = ..., ...}`` is the
    q-model's transmission law; [run] has samples, seed, observables."""
    from .statics.qmodel import make_law
    sc = _Fields(top.raw("scene"), "scene", source)
    name = sc.string("name")
    title = sc.string("title", name)
    sc.done()
    model_raw = top.raw("model")
    params = {k: v for k, v in model_raw.items() if k != "kind"}
    cls = _statics_models()[kind]

    law_keys = set(params.get("q", {})) if isinstance(params.get("q"), dict) else set()

    def blame(e, prefix):
        # messages start with the parameter's name; a law's parameter lives in model.q
        first = str(e).split(" ", 1)[0]
        if first in law_keys:
            prefix = "model.q"
        path = f"{prefix}.{first}" if first.isidentifier() else prefix
        raise SceneError(source, path, str(e)) from None

    if "q" in params:
        if kind != "qmodel":
            raise SceneError(source, "model.q", "only a qmodel takes a transmission law q")
        q = params["q"]
        if not isinstance(q, dict) or not isinstance(q.get("law"), str):
            raise SceneError(source, "model.q", 'must be a table with a law, e.g. '
                                                '{ law = "flat" }')
        try:
            params["law"] = make_law(q["law"], **{k: v for k, v in q.items() if k != "law"})
        except (ValueError, TypeError) as e:
            blame(e, "model.q")
        del params["q"]
    allowed = [p for p in inspect.signature(cls).parameters if p != "self"]
    for key in params:
        if key not in allowed:
            raise SceneError(source, f"model.{key}", f"unknown key; allowed here: "
                             f"{_quoted(['kind', *allowed])}" + _suggest(key, allowed))
    try:
        model = cls(**params)
    except (ValueError, TypeError) as e:
        blame(e, "model")
    run = _Fields(top.raw("run"), "run", source)
    samples = run.integer("samples", 1 if kind == "scalar_pile" else 100, low=1)
    seed = run.raw("seed", None)
    if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool) or seed < 0):
        run.fail("seed", f"must be a non-negative integer, got {seed!r}")
    raw_obs = run.raw("observables")
    if not isinstance(raw_obs, list) or not raw_obs:
        run.fail("observables", "must be a non-empty array of names or tables")
    observables = {}
    for i, item in enumerate(raw_obs):
        item = {"name": item} if isinstance(item, str) else item
        if not isinstance(item, dict) or not isinstance(item.get("name"), str):
            run.fail(f"observables[{i}]", "must be a name or a table with a name")
        observables[item["name"]] = {k: v for k, v in item.items() if k != "name"}
    try:
        model.parse_observables(observables)
    except (ValueError, TypeError) as e:
        raise SceneError(source, "run.observables", str(e)) from None
    run.done(["samples", "seed", "observables"])
    out = _Fields(top.raw("output", {}), "output", source)
    path = out.string("path", f"{name}.nc")
    out.done()
    top.done(["scene", "model", "run", "output"])
    return StaticsScene(name, title, kind, model, samples, seed, observables, path, source,
                        top.data)


def from_table(table, source=""):
    """Validate a parsed TOML table into a :class:`Scene` (dynamics) or a
    :class:`StaticsScene`."""
    top = _Fields(table, "", source)
    model_table = table.get("model")
    if isinstance(model_table, dict) and model_table.get("kind") in MODEL_KINDS[1:]:
        for section in ("scene", "run"):
            if section not in table:
                top.fail(section, f"the [{section}] section is missing")
        return _parse_statics(top, model_table["kind"], source)
    for section in ("scene", "model", "protocol", "run"):
        if section not in table:
            top.fail(section, f"the [{section}] section is missing" if section != "protocol"
                     else "the [[protocol]] steps are missing")
    sc = _Fields(top.raw("scene"), "scene", source)
    name = sc.string("name")
    title = sc.string("title", name)
    sc.done()

    family = _parse_model(_Fields(top.raw("model"), "model", source))
    initial = _parse_initial(top.raw("initial", {}), family, source)

    steps_raw = top.raw("protocol")
    if not isinstance(steps_raw, list) or not steps_raw:
        top.fail("protocol", "must be a non-empty array of tables ([[protocol]])")
    steps = tuple(_parse_step(_Fields(s, f"protocol[{i}]", source), family)
                  for i, s in enumerate(steps_raw))
    schedule = compile(steps)

    run = _parse_run(_Fields(top.raw("run"), "run", source), family, schedule)
    out = _Fields(top.raw("output", {}), "output", source)
    path = out.string("path", f"{name}.nc")
    out.done()
    top.done(["scene", "model", "initial", "protocol", "run", "output"])
    _check_first_trigger(family, initial, steps, source)
    return Scene(name, title, family, initial, steps, run, path, source, table)


def _parse_model(f):
    f.choice("kind", MODEL_KINDS)
    fam_name = f.choice("family", tuple(FAMILIES))
    cls = FAMILIES[fam_name]
    params = {}
    defaults = cls()
    names = tuple(defaults.parameters())
    for key in names:
        if f.has(key):
            params[key] = f.number(key)
    f.done(["kind", "family", *names])
    try:
        return cls(**params)
    except ValueError as e:
        bad = str(e).split(" ", 1)[0]
        raise SceneError(f.source, f.where(bad) if bad in names else f.path, str(e)) from None


def _drive_value(f, key, family):
    """A drive value (T, Gamma, a staircase's from/to, ...), checked by the family."""
    value = f.number(key, low=0.0)
    try:
        family.validate_drive(value)
    except ValueError as e:
        f.fail(key, str(e))
    return value


def _drive(f, family, required=True):
    """The drive value of a step or state, named by the family (T or Gamma)."""
    others = [c.drive for c in FAMILIES.values() if c.drive != family.drive]
    for other in others:
        if f.has(other):
            f.fail(other, f"the {family.name} family's drive is {family.drive}, not {other}")
    if not f.has(family.drive):
        if required:
            f.fail(family.drive, f"is required (the drive of the {family.name} family)")
        return None
    return _drive_value(f, family.drive, family)


def _parse_initial(raw, family, source):
    f = _Fields(raw, "initial", source)
    state = f.choice("state", ("prior", "equilibrium"), "prior")
    drive = _drive(f, family, required=(state == "equilibrium"))
    if state == "prior" and drive is not None:
        f.fail(family.drive, 'only an "equilibrium" state takes a drive')
    if state == "equilibrium" and family.equilibrium_mean_state(drive) is None:
        f.fail(family.drive, f"the {family.name} family has no equilibrium at "
                             f"{family.drive} = {drive:g}"
               + (f" (it needs {family.drive} > Tg = {family.Tg:g})"
                  if family.name == "glass" else "; start from the prior"))
    f.done(["state", family.drive])
    return Initial(state, drive)


STEP_KINDS = ("hold", "staircase", "nowak_cycle", "amplitude_jump", "kovacs")


def _parse_step(f, family):
    kind = f.choice("kind", STEP_KINDS)
    if kind == "amplitude_jump":
        return _parse_amplitude_jump(f, family)
    if kind == "kovacs":
        return _parse_kovacs(f, family)
    if kind == "hold":
        drive = _drive(f, family)
        has_d, has_u = f.has("duration"), f.has("until")
        if has_d and has_u:
            f.fail("duration", "a hold takes exactly one of duration or until, not both")
        if not (has_d or has_u):
            f.missing("duration", "until", message="a hold needs a duration or an until")
        if has_d:
            step = Hold(drive, duration=f.number("duration", low=0.0))
        else:
            step = Hold(drive, until=_parse_trigger(
                _Fields(f.raw("until"), f.where("until"), f.source), family))
        f.done(["kind", family.drive, "duration", "until"])
        return step
    if kind == "staircase":
        start = _drive_value(f, "from", family)
        stop = _drive_value(f, "to", family)
        n = f.integer("n", low=1)
        duration = f.number("duration", low=0.0)
        f.done(["kind", "from", "to", "n", "duration"])
        return Staircase(start, stop, n, duration)
    low = _drive_value(f, "low", family)
    high = _drive_value(f, "high", family)
    if high <= low:
        f.fail("high", f"must be > low = {low:g}, got {high:g}")
    n = f.integer("n", low=2)
    duration = f.number("duration", low=0.0)
    repeats = f.integer("repeats", 1, low=1)
    f.done(["kind", "low", "high", "n", "duration", "repeats"])
    return NowakCycle(low, high, n, duration, repeats)


def _parse_amplitude_jump(f, family):
    """Josserand: ``<drive>_a`` until the trigger fires, then ``<drive>_b`` for duration."""
    a, b = f"{family.drive}_a", f"{family.drive}_b"
    prepare = _drive_value(f, a, family)
    until = _parse_trigger(_Fields(f.raw("until"), f.where("until"), f.source), family)
    then = _drive_value(f, b, family)
    duration = f.number("duration", low=0.0)
    f.done(["kind", a, "until", b, "duration"])
    return AmplitudeJump(prepare, until, then, duration)


def _parse_kovacs(f, family):
    """Kovacs: [<drive>0 for equilibrate,] <drive>1 until the observable reaches its
    equilibrium value at <drive>2 (or ``reaches`` where the family has no equilibrium),
    then <drive>2 for duration."""
    d0, d1, d2 = (f"{family.drive}{i}" for i in range(3))
    means = family.mean_observables()
    observable = f.choice("observable", tuple(means), next(iter(means)))
    t1 = _drive_value(f, d1, family)
    t2 = _drive_value(f, d2, family)
    eq = family.equilibrium_mean_state(t2)
    if f.has("reaches"):
        target = f.number("reaches")
    elif eq is None:
        f.fail(d2, f"the {family.name} family has no equilibrium at {family.drive} = "
                   f"{t2:g}; give the switching value as reaches = ...")
    else:
        target = means[observable].from_state_mean(eq)
    _check_target(f, "reaches", family, observable, target)
    duration = f.number("duration", low=0.0)
    t0 = equilibrate = None
    if f.has(d0) or f.has("equilibrate"):
        t0 = _drive_value(f, d0, family)
        equilibrate = f.number("equilibrate", low=0.0)
    max_duration = f.number("max_duration", Trigger.max_duration, low=0.0)
    f.done(["kind", "observable", d0, "equilibrate", d1, d2, "reaches", "duration",
            "max_duration"])
    return Kovacs(t1, t2, observable, target, duration, t0, equilibrate, max_duration)


def _check_target(f, key, family, name, target):
    m = family.mean_observables()[name]
    lo, hi = sorted(m.from_state_mean(np.array(family.state_range())))
    if not lo < target < hi:
        f.fail(key, f"{name} lies in ({lo:g}, {hi:g}) in the {family.name} family; "
                    f"a target of {target:g} can never be reached")


def _parse_trigger(f, family):
    means = family.mean_observables()
    name = f.choice("observable", tuple(means))
    target = f.number("reaches")
    _check_target(f, "reaches", family, name, target)
    max_duration = f.number("max_duration", Trigger.max_duration, low=0.0)
    f.done(["observable", "reaches", "max_duration"])
    return Trigger(name, target, max_duration)


def _check_first_trigger(family, initial, steps, source):
    """A first-step trigger whose target lies beyond the hold's equilibrium, seen from a
    known initial mean, can never fire: say so before anything runs."""
    first = expand(steps)[0][1]
    if not (isinstance(first, Hold) and first.until is not None):
        return
    if initial.state == "equilibrium":
        m0 = family.equilibrium_mean_state(initial.drive)
    else:
        m0 = float(family.tail_mean_state(family.barrier_range()[0]))
    eq = family.equilibrium_mean_state(first.drive)
    if eq is None:
        return
    obs = family.mean_observables()[first.until.observable]
    target = obs.to_state_mean(first.until.reaches)
    if (m0 < eq < target) or (m0 > eq > target):
        field = "until.reaches" if isinstance(steps[0], Hold) else "reaches"
        raise SceneError(source, f"protocol[0].{field}",
                         f"{obs.name} starts at {obs.from_state_mean(m0):g} and relaxes to "
                         f"{obs.from_state_mean(eq):g} at {family.drive} = {first.drive:g}; "
                         f"it never reaches {first.until.reaches:g}")


def _spacing(raw, f, key, low=0.0):
    """Times given as {log = [a, b, n]}, {linear = [a, b, n]} or {values = [...]}.

    (``[run] times`` may also carry ``from_step = k``: the times then count from the start
    of basic protocol step k, as listed in the output's ``step_description``.)"""
    where = f.where(key)
    g = _Fields(raw, where, f.source)
    given = [k for k in ("log", "linear", "values") if g.has(k)]
    if len(given) != 1:
        g.fail("log", "give exactly one of log = [first, last, n], linear = [first, last, n] "
                      "or values = [...]")
    kind = given[0]
    spec = g.raw(kind)
    g.done(["log", "linear", "values"])
    if not isinstance(spec, list) or not spec:
        g.fail(kind, "must be a non-empty array")
    if kind == "values":
        if len(spec) > MAX_COUNT:
            g.fail(kind, f"at most {MAX_COUNT} values")
        vals = np.array([_check_number(v, g, f"{kind}[{i}]", low, False)
                         for i, v in enumerate(spec)])
    else:
        if len(spec) != 3 or not isinstance(spec[2], int) or isinstance(spec[2], bool) \
                or not 1 <= spec[2] <= MAX_COUNT:
            g.fail(kind, f"must be [first, last, n] with an integer n from 1 to {MAX_COUNT}")
        a = _check_number(spec[0], g, f"{kind}[0]", low if kind == "linear" else 0.0,
                          kind == "log")
        b = _check_number(spec[1], g, f"{kind}[1]", a, False)
        vals = np.geomspace(a, b, spec[2]) if kind == "log" else np.linspace(a, b, spec[2])
    if np.any(np.diff(vals) <= 0):
        g.fail(kind, "must be strictly increasing")
    return tuple(float(v) for v in vals)


def _parse_run(f, family, schedule):
    engine = f.choice("engine", ENGINES, "auto")
    subsystems = f.integer("subsystems", 10_000, low=1, high=10**9)
    replicas = f.integer("replicas", 1, low=1)
    seed = f.raw("seed", None)
    if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool) or seed < 0):
        f.fail("seed", f"must be a non-negative integer, got {seed!r}")
    raw_times = f.raw("times")
    from_step = 0
    if isinstance(raw_times, dict) and "from_step" in raw_times:
        raw_times = dict(raw_times)
        from_step = raw_times.pop("from_step")
        if not isinstance(from_step, int) or isinstance(from_step, bool) or \
                not 0 <= from_step < schedule.n_steps:
            f.fail("times.from_step", f"must be the index of a protocol step, 0 to "
                                      f"{schedule.n_steps - 1} (steps: "
                                      f"{'; '.join(schedule.descriptions)}), got {from_step!r}")
    times = _spacing(raw_times, f, "times")
    end = schedule.fixed_end()
    if end is not None:
        start = float(schedule.duration[schedule.step < from_step].sum())
        if start + times[-1] > end * (1 + 1e-12):
            f.fail("times", f"the last output time {start + times[-1]:g} is after the "
                            f"protocol's end {end:g}")
    trigger_rtol = f.number("trigger_rtol", 1e-3, low=0.0, high=0.1)
    accuracy = f.number("accuracy", 1e-6, low=1e-12, low_open=False, high=0.1)
    raw_obs = f.raw("observables")
    if not isinstance(raw_obs, list) or not raw_obs:
        f.fail("observables", "must be a non-empty array of names or tables")
    requests = []
    for i, item in enumerate(raw_obs):
        requests.append(_parse_observable(item, f, f"observables[{i}]", family))
    names = [r.name for r in requests]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        f.fail("observables", f"{_quoted(sorted(dup))} asked for twice")
    f.done(["engine", "subsystems", "replicas", "seed", "times", "observables",
            "trigger_rtol", "accuracy"])
    return RunSpec(engine, subsystems, replicas, seed, times, tuple(requests), trigger_rtol,
                   accuracy, from_step)


def _parse_observable(item, f, key, family):
    allowed = obs_registry.known_names(family)
    if isinstance(item, str):
        item = {"name": item}
    g = _Fields(item, f.where(key), f.source)
    name = g.choice("name", allowed)
    if name == "histogram":
        if g.has("edges"):
            edges = _spacing({"values": g.raw("edges")}, g, "edges", low=-math.inf)
            if len(edges) < 2:
                g.fail("edges", "needs at least two edges")
        else:
            bins = g.integer("bins", 50, low=1, high=10**5)
            lo, hi = family.default_histogram_range()
            rng = g.raw("range", [lo, hi])
            if not isinstance(rng, list) or len(rng) != 2:
                g.fail("range", "must be [low, high]")
            lo = _check_number(rng[0], g, "range[0]")
            hi = _check_number(rng[1], g, "range[1]", lo, True)
            if not math.isfinite(hi - lo):
                g.fail("range", f"is too wide to cut into bins: [{lo:g}, {hi:g}]")
            edges = tuple(np.linspace(lo, hi, bins + 1))
        g.done(["name", "bins", "range", "edges"])
        return ObservableRequest(name, edges=tuple(edges))
    if name == "correlation":
        tw = _spacing(_as_spacing(g.raw("t_w")), g, "t_w")
        lags = _spacing(_as_spacing(g.raw("lags")), g, "lags", low=0.0)
        g.done(["name", "t_w", "lags"])
        return ObservableRequest(name, t_w=tw, lags=lags)
    g.done(["name"])
    return ObservableRequest(name)


def _as_spacing(raw):
    return {"values": raw} if isinstance(raw, list) else raw


# -- writing --------------------------------------------------------------------------

def dump_toml(table):
    """TOML text for a scene table (tables, arrays of tables, inline values)."""
    lines = []

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int):
            return str(v)
        if isinstance(v, float):
            return repr(v) if math.isfinite(v) else ("nan" if v != v else
                                                     ("inf" if v > 0 else "-inf"))
        if isinstance(v, str):
            return _basic_string(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{_key(k)} = {value(x)}" for k, x in v.items()) + " }"
        raise TypeError(f"cannot write {type(v).__name__} to TOML")

    def is_table_array(v):
        return isinstance(v, list) and v and all(isinstance(x, dict) for x in v)

    plain = {k: v for k, v in table.items()
             if not isinstance(v, dict) and not is_table_array(v)}
    for k, v in plain.items():
        lines.append(f"{_key(k)} = {value(v)}")
    for k, v in table.items():
        if isinstance(v, dict):
            lines.append(f"\n[{_key(k)}]")
            lines.extend(f"{_key(a)} = {value(b)}" for a, b in v.items())
        elif is_table_array(v):
            for item in v:
                lines.append(f"\n[[{_key(k)}]]")
                lines.extend(f"{_key(a)} = {value(b)}" for a, b in item.items())
    return "\n".join(lines).lstrip("\n") + "\n"


_ESCAPES = {"\\": "\\\\", '"': '\\"', "\b": "\\b", "\t": "\\t", "\n": "\\n",
            "\f": "\\f", "\r": "\\r"}


def _basic_string(text):
    """A TOML basic string: quotes, backslashes and control characters escaped."""
    out = []
    for ch in text:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _key(k):
    bare = k and all(c.isascii() and (c.isalnum() or c in "_-") for c in k)
    return k if bare else _basic_string(k)
