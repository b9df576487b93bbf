# %% [markdown]
# # The Kovacs memory effect in the trap model
#
# Notes, "Slow compaction": prepare a glass at a low temperature T1 and wait until its
# energy has reached the *equilibrium* value of a higher temperature T2, then heat it to
# T2. If the energy were the only state variable nothing would happen. In the exponential
# trap model (depth E, prior exp(-E/Tg)/Tg, tau = tau0 exp(E/T)) the energy instead
# leaves E_eq(T2) = T2 Tg / (T2 - Tg), goes through one extremum and only then relaxes
# back: the distribution of depths, not its mean, is the state. The deeper the first
# quench, the larger the hump.
#
# Set GLASSGRAIN_QUICK=1 for a fast, smaller run (the tests do).

# %%
import os
import pathlib

import numpy as np

import glassgrain
from glassgrain import plot

QUICK = os.environ.get("GLASSGRAIN_QUICK") == "1"
ROOT = pathlib.Path(glassgrain.__file__).resolve().parents[1]
scene = glassgrain.load_scene(ROOT / "protocols" / "kovacs_glass.toml")

# %% [markdown]
# The master equation gives the exact curves; three depths of the first quench.

# %%
runs = {T1: glassgrain.run(scene, engine="master", overrides={"protocol[0].T1": T1})
        for T1 in (1.3, 1.2, 1.1)}
T2 = scene.protocol[0].T2
E_eq = T2 * scene.model.Tg / (T2 - scene.model.Tg)
for T1, ds in runs.items():
    dep = ds["energy"] - E_eq
    j = int(np.argmax(np.abs(dep.values)))
    print(f"T1 = {T1}: extremum {float(dep[j]):+.4f} at t - t_sw = {float(ds.time[j]):.3g}")

# %% [markdown]
# The stochastic engine (independent traps, exact event-driven kernel) shows the same
# hump with its replica spread.

# %%
small = {"protocol[0].duration": 300.0 if QUICK else 1.0e4,
         "run.times": {"log": [1.0, 300.0 if QUICK else 1.0e4, 31], "from_step": 1}}
stoch = glassgrain.run(scene, engine="stochastic", replicas=4,
                       subsystems=5_000 if QUICK else 50_000, overrides=small)
fig = plot.figure(stoch, kind="kovacs")
fig.savefig("kovacs.png", dpi=80)
plot.figure(runs[1.2], kind="kovacs").savefig("kovacs_master.png", dpi=80)
