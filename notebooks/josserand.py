# %% [markdown]
# # Josserand's amplitude-jump memory
#
# Notes, "Slow compaction": tap three packings at weak, moderate and strong amplitude
# until they reach the same density, then tap all three at the moderate amplitude. The
# weakly prepared packing first *dilates*; the strongly prepared one compacts faster than
# the reference. In the granular trap model (free volume phi, tau = exp(A/(Gamma phi)),
# prior 3 phi^2) the preparation leaves different distributions of free volume behind
# the same mean.

# %%
import os
import pathlib

import glassgrain
from glassgrain import plot

QUICK = os.environ.get("GLASSGRAIN_QUICK") == "1"
ROOT = pathlib.Path(glassgrain.__file__).resolve().parents[1]
names = ("weak", "moderate", "strong")
scenes = {n: glassgrain.load_scene(ROOT / "protocols" / f"josserand_{n}.toml") for n in names}
over = {"protocol[0].duration": 1.0e4 if QUICK else 1.0e6}
if QUICK:
    over["run.times"] = {"log": [1.0e-2, 1.0e4, 61], "from_step": 1}
runs = {n: glassgrain.run(s, engine="master", overrides=over) for n, s in scenes.items()}

# %% [markdown]
# Density 10 taps after the jump, and the switch times (taps of preparation):

# %%
for n, ds in runs.items():
    rho10 = float(ds["density"].interp(time=10.0))
    print(f"{n:>9}: switch at {float(ds.step_start[1]):9.4g} taps; "
          f"density 10 taps after the jump {rho10:.4f} (jump at 0.6)")

# %%
fig = plot.figure(list(runs.values()), kind="josserand")
fig.savefig("josserand.png", dpi=80)
