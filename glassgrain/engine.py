"""From a Scene to a Dataset: pick the engine, run it, assemble the output.

This is the layer between the scene and the engines: it compiles the protocol, chooses
``master`` or ``stochastic`` (``auto`` picks the master equation when every requested
observable is an ensemble mean or a distribution), derives the replicas' random streams
from one root SeedSequence, and turns either engine's result into the same Dataset.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import tempfile

import numpy as np

from . import observables as obs_registry
from . import output, rng as rng_mod
from .dynamics import kernel, master
from .protocol import TriggerError
from .scene import Scene, SceneError, StaticsScene, load_scene

# Keyword overrides of run() and the scene keys they set.
_RUN_KEYS = ("engine", "replicas", "subsystems", "seed", "samples")


def apply_overrides(scene, overrides, run_overrides):
    """The scene (loaded if a path) with dotted ``overrides`` and the ``run.<key>``
    shortcuts (engine, replicas, subsystems, seed, samples) applied and validated."""
    if not isinstance(scene, (Scene, StaticsScene)):
        scene = load_scene(scene)
    unknown = set(run_overrides) - set(_RUN_KEYS)
    if unknown:
        raise TypeError(f"unknown override(s) {sorted(unknown)}; use overrides= for "
                        f"scene keys")
    changes = dict(overrides or {})
    changes.update({f"run.{k}": v for k, v in run_overrides.items() if v is not None})
    return scene.with_overrides(changes) if changes else scene


def choose_engine(scene):
    """(engine, reason): the engine to use for this scene and why."""
    if isinstance(scene, StaticsScene):
        return "statics", f"{scene.kind} compute object"
    if scene.run.engine != "auto":
        return scene.run.engine, "as asked"
    kinds = {obs_registry.kind(r.name) for r in scene.run.observables}
    if kinds <= {"mean", "distribution"}:
        return "master", "auto: every observable is an ensemble mean or distribution"
    return "stochastic", "auto: an observable needs replica fluctuations"


class RunCheckpoint:
    """A folder holding a stochastic run's replicas between blocks (kernel.simulate's
    ``checkpoint``): ``manifest.json`` (the scene, the root entropy, the version) and one
    ``replica-00003.npz`` per replica, each written to a temporary file and renamed.

    A folder whose manifest belongs to another run is an error naming the folder, never
    mixed in. Without a seed in the scene, a matching folder's recorded entropy is
    adopted, so rerunning the same command resumes. Remove the folder (``clear``) once
    the output is written.
    """

    MANIFEST = "manifest.json"

    def __init__(self, folder, scene):
        self.folder = os.fspath(folder)
        self.scene = scene

    def root(self, requested):
        """The run's root SeedSequence, checking (or writing) the manifest."""
        path = os.path.join(self.folder, self.MANIFEST)
        mine = {"scene": self.scene.to_toml(), "version": output.versions()}
        if os.path.exists(path):
            try:
                with open(path) as f:
                    found = json.load(f)
            except (OSError, ValueError) as e:
                raise SceneError(self.folder, "", f"unreadable checkpoint manifest ({e}); "
                                                  f"remove the folder") from None
            if found.get("scene") != mine["scene"] or (
                    requested is not None and found.get("entropy") != str(requested.entropy)):
                raise SceneError(self.folder, "", "this checkpoint folder belongs to another "
                                                  "run (scene or seed differ); remove it or "
                                                  "write elsewhere")
            return np.random.SeedSequence(int(found["entropy"]))
        root = requested if requested is not None else rng_mod.root_sequence(None)
        os.makedirs(self.folder, exist_ok=True)
        _write_atomic(path, json.dumps(dict(mine, entropy=str(root.entropy))).encode())
        return root

    def _file(self, rep):
        return os.path.join(self.folder, f"replica-{rep:05d}.npz")

    def load(self, rep):
        if not os.path.exists(self._file(rep)):
            return None
        with np.load(self._file(rep)) as f:
            return {k: f[k] for k in f.files}

    def save(self, rep, state):
        buf = io.BytesIO()
        np.savez(buf, **state)
        _write_atomic(self._file(rep), buf.getvalue())

    def clear(self):
        shutil.rmtree(self.folder, ignore_errors=True)


def _write_atomic(path, data):
    fd, tmp = tempfile.mkstemp(prefix=".part-", dir=os.path.dirname(path))
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def run(scene, *, overrides=None, progress=None, rng=None, checkpoint=None,
        **run_overrides):
    """Run a scene and return its Dataset.

    Parameters
    ----------
    scene : Scene or path
    overrides : dict, optional
        Dotted scene keys to set first, e.g. ``{"model.Tg": 0.8, "protocol[0].T": 1.2}``.
    progress : callable(fraction, message) or None
    rng : None, int, SeedSequence or Generator, optional
        The run's root randomness (SPEC 7), in place of the scene's ``run.seed``; a sweep
        passes each task its own spawned SeedSequence.
    checkpoint : path, optional
        Stochastic engine: a folder where each replica's state is saved after every
        block, so that the same call resumes after a crash (see :class:`RunCheckpoint`);
        the caller removes it once the output is safe.
    **run_overrides
        ``engine``, ``replicas``, ``subsystems``, ``seed``: shortcuts for ``run.<key>``.
    """
    scene = apply_overrides(scene, overrides, run_overrides)
    if isinstance(scene, StaticsScene):
        return _run_statics(scene, rng, progress)

    engine, reason = choose_engine(scene)
    family, schedule, spec = scene.family, scene.schedule, scene.run
    times = np.array(spec.times)
    hist = obs_registry.find(spec.observables, "histogram")
    corr = obs_registry.find(spec.observables, "correlation")
    edges = np.array(hist.edges) if hist else None
    tw = np.array(corr.t_w) if corr else None
    lags = np.array(corr.lags) if corr else None
    initial_drive = scene.initial.drive if scene.initial.state == "equilibrium" else None
    requested = spec.seed if rng is None else rng
    store = None
    if checkpoint is not None and engine == "stochastic":
        store = RunCheckpoint(checkpoint, scene)
        root = store.root(None if requested is None else rng_mod.root_sequence(requested))
    else:
        root = rng_mod.root_sequence(requested)
    # progress is counted against the fixed durations (a triggered hold's length is
    # unknown until it fires)
    horizon = float(np.nansum(schedule.duration)) or 1.0

    try:
        if engine == "master":
            sol = master.solve(
                family, schedule, times, initial_drive=initial_drive, hist_edges=edges,
                corr_tw=tw, corr_lags=lags, accuracy=spec.accuracy,
                times_from_step=spec.times_from_step,
                progress=None if progress is None else
                (lambda f: progress(f, "master equation")))
            extra_attrs = {f"grid_{k}": v for k, v in sol.grid.items()}
        else:
            def report(rep, t):
                if progress is not None:
                    frac = (rep + min(t / horizon, 1.0)) / spec.replicas
                    progress(frac, f"replica {rep + 1}/{spec.replicas}, t = {t:.3g}")
            sol = kernel.simulate(
                family, schedule, times, subsystems=spec.subsystems,
                replicas=spec.replicas,
                rng_for_replica=lambda i: rng_mod.child_generator(root, i),
                initial_drive=initial_drive, hist_edges=edges, corr_tw=tw, corr_lags=lags,
                trigger_rtol=spec.trigger_rtol, times_from_step=spec.times_from_step,
                checkpoint=store, progress=report)
            extra_attrs = {"subsystems": spec.subsystems, "replicas": spec.replicas}
    except TriggerError as e:
        raise SceneError(scene.source, "", str(e)) from None

    return _dataset(scene, engine, reason, root, times, sol, extra_attrs, edges, tw, lags)


def _dataset(scene, engine, reason, root, times, sol, extra_attrs, edges, tw, lags):
    family, schedule = scene.family, scene.schedule
    stochastic = engine == "stochastic"
    lead = ("replica",) if stochastic else ()
    variables = obs_registry.to_variables(family, scene.run.observables, times, sol,
                                          stochastic, scene.run.times_from_step == 0)
    variables["step_start"] = (lead + ("step",), sol.step_start,
                               {"long_name": "start time of each protocol step",
                                "units": "1"})
    if schedule.has_triggers and stochastic:
        variables["switch_bracket"] = (
            lead + ("step",), sol.switch_bracket,
            {"long_name": "width of the check interval in which a triggered hold switched "
                          "(the located switch time is its upper end)", "units": "1"})
    time_name = "number of taps" if family.name == "granular" else "time"
    origin = scene.run.times_from_step
    since = ("the protocol start" if origin == 0 else
             f"the start of step {origin} ({schedule.descriptions[origin]})")
    coords = {
        "time": (("time",), times, {"long_name": f"{time_name} since {since}, in units of "
                                                 f"the hop time scale", "units": "1",
                                    "origin_step": origin}),
        "time_absolute": (lead + ("time",), sol.output_time,
                          {"long_name": f"{time_name} since the protocol start",
                           "units": "1"}),
        "drive": (lead + ("time",), sol.drive,
                  {"long_name": f"drive {family.drive} in force", "units": "1"}),
        "step": (lead + ("time",), sol.step,
                 {"long_name": "index of the active protocol step (-1 after the end)",
                  "units": "1"}),
        "step_description": (("step",), np.array(schedule.descriptions, dtype=object),
                             {"long_name": "protocol step"}),
    }
    if stochastic:
        coords["replica"] = (("replica",), np.arange(scene.run.replicas), {"units": "1"})
    if edges is not None:
        coords["bin"] = (("bin",), 0.5 * (edges[1:] + edges[:-1]),
                         {"long_name": f"bin centre of {family.state}", "units": "1"})
        coords["bin_lower"] = (("bin",), edges[:-1], {"units": "1"})
        coords["bin_upper"] = (("bin",), edges[1:], {"units": "1"})
    if tw is not None:
        coords["t_w"] = (("t_w",), tw, {"long_name": "waiting time", "units": "1"})
        coords["lag"] = (("lag",), lags, {"long_name": "lag after t_w", "units": "1"})
    attrs = {
        "title": scene.title,
        "source": f"glassgrain {engine} engine, trap model ({family.name} family)",
        "scene_name": scene.name,
        "scene": scene.to_toml(),
        "engine": engine,
        "engine_choice": reason,
        "family": family.name,
        "drive_name": family.drive,
        "seed_entropy": rng_mod.entropy_string(root) if stochastic else "none (deterministic)",
        "seed_spawn_key": " ".join(str(k) for k in root.spawn_key),
        "versions": output.versions(),
        "ramp_treatment": "piecewise-constant drive: ramps are staircases, resolution in "
                          "step_description",
        "trigger_rtol": scene.run.trigger_rtol,
        **extra_attrs,
    }
    return output.make_dataset(variables=variables, coords=coords, attrs=attrs)


def _run_statics(scene, rng, progress):
    """A statics scene: configure, compute, read the compute object's variables (the
    freud pattern), on the same root SeedSequence and output conventions as dynamics."""
    root = rng_mod.root_sequence(scene.seed if rng is None else rng)
    model = scene.model
    report = None if progress is None else (
        lambda done, total: progress(done / total, f"{scene.kind}: {done}/{total}"))
    try:
        if scene.kind == "scalar_pile":
            model.compute(observables=tuple(scene.observables))
        else:
            model.compute(scene.samples, rng=root, observables=scene.observables,
                          progress=report)
    except ValueError as e:
        raise SceneError(scene.source, "run.observables", str(e)) from None
    attrs = {
        # the model's own attributes (scheme, parameters), then the run's provenance
        **{k: v for k, v in getattr(model, "attrs", {}).items()},
        "title": scene.title,
        "source": f"glassgrain statics, {scene.kind}",
        "scene_name": scene.name,
        "scene": scene.to_toml(),
        "engine": "statics",
        "model_kind": scene.kind,
        "samples": scene.samples,
        "seed_entropy": rng_mod.entropy_string(root),
        "seed_spawn_key": " ".join(str(k) for k in root.spawn_key),
        "versions": output.versions(),
    }
    return output.make_dataset(variables=model.variables, coords=model.coords, attrs=attrs)
