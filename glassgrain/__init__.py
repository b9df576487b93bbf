"""glassgrain: stochastic physics of granular compaction and memory.

Public API::

    scene = glassgrain.load_scene("protocols/kovacs_glass.toml")
    ds = glassgrain.run(scene, engine="master")          # an xarray.Dataset
    glassgrain.write_netcdf(ds, "out.nc")

Every model kind is registered in :mod:`glassgrain.registry` (the built-in ones in
:mod:`glassgrain.models`); ``register`` adds one. ``simulate`` and ``solve`` are the trap
model's two engines for callers who build families and schedules themselves (see
glassgrain.dynamics, glassgrain.protocol and glassgrain.saveat).
"""

__version__ = "0.1.0"

from .dynamics.trap import Glass, Granular  # noqa: E402
from .engine import choose_engine, run  # noqa: E402
from .ensemble import sweep  # noqa: E402
from .errors import SceneError, UserError  # noqa: E402
from .output import write_netcdf  # noqa: E402
from .protocol import Hold, NowakCycle, Staircase, Trigger, TriggerError  # noqa: E402
from .registry import ModelSpec, register  # noqa: E402
from .saveat import Request, SaveAt  # noqa: E402
from .scene import Scene, load_scene, loads_scene  # noqa: E402

__all__ = [
    "Glass", "Granular", "Hold", "ModelSpec", "NowakCycle", "Request", "SaveAt", "Scene",
    "SceneError", "Staircase", "Trigger", "TriggerError", "UserError", "choose_engine",
    "load_scene", "loads_scene", "register", "run", "simulate", "solve", "sweep",
    "write_netcdf",
]


def __getattr__(name):
    # the engines load numba: imported on first use, so that ``glassgrain check`` and
    # ``import glassgrain`` stay fast
    if name == "simulate":
        from .dynamics.kernel import simulate
        return simulate
    if name == "solve":
        from .dynamics.master import solve
        return solve
    raise AttributeError(f"module 'glassgrain' has no attribute {name!r}")
