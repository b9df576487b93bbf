"""glassgrain: stochastic physics of granular compaction and memory.

Public API::

    scene = glassgrain.load_scene("protocols/kovacs_glass.toml")
    ds = glassgrain.run(scene, engine="master")          # an xarray.Dataset
    glassgrain.write_netcdf(ds, "out.nc")

``simulate`` and ``solve`` are the two engines for callers who build families and
schedules themselves (see glassgrain.dynamics and glassgrain.protocol).
"""

from .dynamics.kernel import simulate
from .dynamics.master import solve
from .dynamics.trap import Glass, Granular
from .engine import choose_engine, run
from .ensemble import sweep
from .output import write_netcdf
from .protocol import Hold, NowakCycle, Staircase, Trigger, TriggerError
from .scene import Scene, SceneError, load_scene, loads_scene

__version__ = "0.1.0"

__all__ = [
    "Glass", "Granular", "Hold", "NowakCycle", "Scene", "SceneError", "Staircase",
    "Trigger", "TriggerError", "choose_engine", "load_scene", "loads_scene", "run",
    "simulate", "solve", "sweep", "write_netcdf",
]
