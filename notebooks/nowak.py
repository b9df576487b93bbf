# %% [markdown]
# # The Nowak annealing cycle
#
# Notes, "Slow compaction": raise the tapping amplitude Gamma in steps from a loose
# packing, then lower it. The density first rises along an irreversible branch; on the
# way down it stays high, and later cycles follow a nearly reversible upper branch. The
# two branches meet near the top of the cycle; a slower ramp compacts further.

# %%
import os
import pathlib

import numpy as np

import glassgrain
from glassgrain import plot

QUICK = os.environ.get("GLASSGRAIN_QUICK") == "1"
ROOT = pathlib.Path(glassgrain.__file__).resolve().parents[1]
fast = glassgrain.run(ROOT / "protocols" / "nowak_cycle.toml", engine="master")
slow = glassgrain.run(ROOT / "protocols" / "nowak_cycle_slow.toml", engine="master")

# %% [markdown]
# The gap between the branches of the first cycle, at each Gamma of the rise:

# %%
for name, ds in (("1e3 taps/stair", fast), ("1e4 taps/stair", slow)):
    g, rho = ds["drive"].values, ds["density"].values
    top = int(np.argmax(g))
    up, down = rho[:top + 1], rho[top:2 * top + 1][::-1]
    print(name, "gap down - up:", np.round(down - up, 3))

# %%
plot.figure(fast, kind="nowak").savefig("nowak.png", dpi=80)
plot.figure(slow, kind="nowak").savefig("nowak_slow.png", dpi=80)
