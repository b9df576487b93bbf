"""Fuzzing the scene boundary through the CLI, in process (DESIGN.md, "Scene files": a
bad value is an error that names the file; the CLI prints it and exits with status 2,
never a traceback; no partial output).

Valid base scenes get random mutations (deleted keys, renamed keys, wrong types, random
TOML values, NaN/inf, negative numbers, random unicode, damaged text or bytes) and are
fed to ``cli.main(["check", path])`` and ``cli.main(["run", path, "-o", out, ...])``.
Properties: no exception escapes (SystemExit from argparse aside), the status is 0 or
2, a status 2 names the file and leaves no output (nor a temporary part file), a status
0 of ``run`` leaves the output.

Inputs that currently break these properties are excluded from the strategies and kept
as strict xfail reproducers at the end of this file (huge counts, extreme magnitudes).
Each example runs under a 20 s alarm: a hang is a failure, not a pass.
"""

from __future__ import annotations

import contextlib
import datetime
import io
import math
import os
import signal
import tempfile
import tomllib

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from glassgrain import cli

import scene_files

BASES = [scene_files.text(name) for name in (
    "glass_hold_staircase",      # glass: hold + staircase, every observable kind
    "granular_nowak_master",     # granular: nowak cycle, master engine
    "glass_kovacs",              # glass: Kovacs from equilibrium, trigger, times from a later step
)]
BASE_TABLES = [tomllib.loads(t) for t in BASES]

# -- values -------------------------------------------------------------------------------
no_surrogates = st.characters(blacklist_categories=("Cs",))
texts = st.one_of(st.text(no_surrogates, max_size=12),
                  st.sampled_from(["master", "auto", "stochastic", "glass", "granular",
                                   "hold", "staircase", "kovacs", "energy", "histogram",
                                   "correlation", "prior", "equilibrium", "T", "Gamma"]))
# Magnitudes are kept where the engines' work stays small (see the xfail reproducers for
# what lies beyond): counts up to 50, floats within 1e-3 .. 1e3 in size, plus specials
# (a hold of 1e3 at tau0 = 1e-3 is 5e7 hops for 50 subsystems: seconds, not minutes).
floats = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, -1.0, 1e-3, 0.5, 1.0, 2.0,
                     1e3, -1e3]),
    st.floats(min_value=-1e3, max_value=1e3, allow_nan=False).filter(
        lambda v: v == 0 or abs(v) >= 1e-3))
ints = st.integers(min_value=-5, max_value=50)
datetimes = st.sampled_from([datetime.datetime(2024, 6, 11, 12, 0),
                             datetime.date(1999, 12, 31), datetime.time(7, 30)])
scalars = st.one_of(floats, ints, st.booleans(), texts, datetimes)
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4),
    st.dictionaries(st.text(no_surrogates, min_size=1, max_size=6), inner, max_size=3)),
    max_leaves=6)


# -- writing any table back to TOML ----------------------------------------------------
def _str(s):
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _val(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if v != v else ("inf" if v == math.inf else
                                     "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return _str(v)
    if isinstance(v, (datetime.datetime, datetime.date, datetime.time)):
        return v.isoformat()
    if isinstance(v, list):
        return "[" + ", ".join(_val(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_str(str(k))} = {_val(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def to_toml(table):
    """Top-level scalars, then tables and arrays of tables; everything deeper inline."""
    lines = []
    for k, v in table.items():
        if not isinstance(v, dict) and not (isinstance(v, list) and v and
                                            all(isinstance(x, dict) for x in v)):
            lines.append(f"{_str(k)} = {_val(v)}")
    for k, v in table.items():
        if isinstance(v, dict):
            lines.append(f"[{_str(k)}]")
            lines.extend(f"{_str(str(a))} = {_val(b)}" for a, b in v.items())
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                lines.append(f"[[{_str(k)}]]")
                lines.extend(f"{_str(str(a))} = {_val(b)}" for a, b in item.items())
    return "\n".join(lines) + "\n"


# -- mutations ------------------------------------------------------------------------
def paths(node, prefix=()):
    """Every (container, key) pair in a nested table."""
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for k, v in items:
        yield prefix + (k,)
        if isinstance(v, (dict, list)):
            yield from paths(v, prefix + (k,))


def _parent(table, path):
    node = table
    for k in path[:-1]:
        node = node[k]
    return node


@st.composite
def mutated_scene(draw):
    """(file bytes, description) of a base scene with 1-3 random mutations."""
    import copy

    table = copy.deepcopy(draw(st.sampled_from(BASE_TABLES)))
    notes = []
    for _ in range(draw(st.integers(1, 3))):
        all_paths = list(paths(table))
        if not all_paths:
            break
        path = draw(st.sampled_from(all_paths))
        parent, key = _parent(table, path), path[-1]
        op = draw(st.sampled_from(["delete", "rename", "replace", "special", "negate",
                                   "insert", "scale", "scale"]))
        if op == "delete":
            del parent[key]
        elif op == "rename" and isinstance(parent, dict):
            parent[draw(st.text(no_surrogates, min_size=1, max_size=8))] = parent.pop(key)
        elif op == "replace":
            parent[key] = draw(values)
        elif op == "special":
            parent[key] = draw(st.sampled_from([math.nan, math.inf, -math.inf, -1, 0,
                                                -0.5, "", "\u00e9\u2603\U0001F600", [],
                                                {}, True]))
        elif op == "negate" and isinstance(parent[key], (int, float)) \
                and not isinstance(parent[key], bool):
            parent[key] = -parent[key]
        elif op == "scale" and isinstance(parent[key], (int, float)) \
                and not isinstance(parent[key], bool):
            # mostly still valid: exercises the engines, not only the validation
            v = parent[key] * draw(st.sampled_from([0.5, 0.9, 1.1, 2.0]))
            parent[key] = int(v) if isinstance(parent[key], int) else v
        elif op == "insert" and isinstance(parent, dict):
            parent[draw(st.text(no_surrogates, min_size=1, max_size=8))] = draw(values)
        notes.append(f"{op} {path}")
    data = to_toml(table).encode("utf-8")
    damage = draw(st.sampled_from(["none"] * 12 + ["unicode", "truncate", "bytes"]))
    if damage == "unicode":
        at = draw(st.integers(0, len(data)))
        data = data[:at] + draw(st.text(no_surrogates, min_size=1, max_size=5)).encode() \
            + data[at:]
    elif damage == "truncate":
        data = data[:draw(st.integers(0, len(data)))]
    elif damage == "bytes":
        at = draw(st.integers(0, len(data)))
        data = data[:at] + draw(st.binary(min_size=1, max_size=4)) + data[at:]
    notes.append(f"damage {damage}")
    return data, "; ".join(notes)


class Hang(BaseException):
    pass


@contextlib.contextmanager
def alarm(seconds):
    def handler(signum, frame):
        raise Hang(f"no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, handler)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def call(argv):
    """(status, stdout, stderr) of cli.main in process; SystemExit counts as a status."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), alarm(20):
        try:
            status = cli.main(argv)
        except SystemExit as e:          # argparse only
            status = e.code
    return status, out.getvalue(), err.getvalue()


def leftovers(folder):
    return [f for f in os.listdir(folder) if f.endswith(".part")]


FUZZ = settings(max_examples=400, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@FUZZ
@given(mutated_scene())
def test_check_never_tracebacks(scene):
    data, notes = scene
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "scene\u00e9.toml")
        with open(path, "wb") as f:
            f.write(data)
        status, out, err = call(["check", path])
        event(f"check status {status}")
        assert status in (0, 2), (notes, status, err)
        if status == 2:
            assert path in err, (notes, err)
        else:
            assert "ok" in out


@settings(FUZZ, max_examples=400)
@given(mutated_scene())
def test_run_never_tracebacks_and_leaves_no_partial_output(scene):
    data, notes = scene
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "scene.toml")
        out = os.path.join(tmp, "out.nc")
        with open(path, "wb") as f:
            f.write(data)
        status, _, err = call(["run", path, "-o", out, "--subsystems", "50",
                               "--replicas", "1"])
        event(f"run status {status}")
        assert status in (0, 2), (notes, status, err)
        assert not leftovers(tmp), notes
        if status == 2:
            assert path in err, (notes, err)
            assert not os.path.exists(out), notes
        else:
            assert os.path.exists(out), notes


def test_the_bases_are_valid_and_run(tmp_path):
    for i, text in enumerate(BASES):
        path = tmp_path / f"base{i}.toml"
        path.write_text(text)
        assert call(["check", str(path)])[0] == 0
        status, _, err = call(["run", str(path), "-o", str(tmp_path / f"o{i}.nc"),
                               "--subsystems", "50"])
        assert status == 0, err


def test_round_trip_of_the_writer():
    for t in BASE_TABLES:
        assert tomllib.loads(to_toml(t)) == t


# -- reproducers of inputs that break the properties today (strict xfail) -----------------
GLASS_HOLD = """
[scene]
name = "repro"
[model]
kind = "trap"
family = "glass"
Tg = {Tg}
tau0 = {tau0}
[[protocol]]
kind = "staircase"
from = {lo}
to = {hi}
n = {n}
duration = 5.0
[run]
engine = "{engine}"
accuracy = {acc}
times = {{ log = [0.1, 15.0, {nt}] }}
observables = ["energy"]
"""
DEFAULTS = dict(Tg=1.0, tau0=1.0, lo=0.8, hi=1.6, n=3, engine="master", acc=1e-3, nt=5)

# (changes to DEFAULTS, command, seconds allowed)
REPRO = {
    # was a MemoryError traceback: n had no upper bound (np.linspace of 1e18 stairs)
    "staircase_n_1e18": (dict(n=10**18), "check", 10),
    # was an IndexError traceback from linspace(2**63 - 1)
    "staircase_n_int64_max": (dict(n=2**63 - 1), "check", 10),
    # was a MemoryError traceback: times = {log = [a, b, 1e12]}
    "times_n_1e12": (dict(nt=10**12), "check", 10),
    # was an OverflowError traceback in the master engine: tau0 = 1e-308 (lr0 = 709)
    "tau0_1e-308_master": (dict(tau0=1e-308), "run", 3),
    # hung (accuracy > 0 had no lower bound: steps_per_decade ~ 0.25 a^(-1/3) = 2.5e99)
    "accuracy_1e-300_master": (dict(acc=1e-300), "run", 3),
    # hung and grew memory: T = 1e-320 gives beta = 1/T = inf in the master engine
    "drive_1e-320_master": (dict(lo=1e-320), "run", 3),
    # hung: Tg = 1e308 in the master engine
    "Tg_1e308_master": (dict(Tg=1e308), "run", 3),
    # was status 0 with <E> = nan everywhere (overflow warnings in master.py): T = 1e308
    "drive_1e308_master_nan": (dict(hi=1e308), "run", 10),
}


@pytest.mark.parametrize("name", sorted(REPRO))
def test_known_breakers_are_user_errors(name, tmp_path):
    """Each input that once broke the engines (traceback, hang, nan) is now refused at
    the scene boundary: exit status 2 naming the file, quickly, with no output file."""
    changes, command, seconds = REPRO[name]
    path = tmp_path / "repro.toml"
    path.write_text(GLASS_HOLD.format(**{**DEFAULTS, **changes}))
    out_nc = tmp_path / "o.nc"
    argv = ["check", str(path)] if command == "check" else ["run", str(path), "-o", str(out_nc)]
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
                alarm(seconds):
            status = cli.main(argv)
    except Hang as e:
        pytest.fail(f"hang: {e}")
    assert status == 2, err.getvalue()
    assert str(path) in err.getvalue() and "Traceback" not in err.getvalue()
    assert not out_nc.exists()
