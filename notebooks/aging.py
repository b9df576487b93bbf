# %% [markdown]
# # Aging below the glass transition
#
# In the exponential trap model below Tg (x = T/Tg < 1) the mean trapping time is
# infinite: the system ages. The probability that a trap has not been left between t_w
# and t_w + lag, Pi(t_w + lag, t_w), depends on lag / t_w at large t_w: the older the
# system, the slower its dynamics (Bouchaud 1992; Monthus & Bouchaud 1996). The limit is
# (sin(pi x)/pi) * integral over u in [lag/(t_w+lag), 1] of (1-u)^(x-1) u^(-x).

# %%
import os
import pathlib

import numpy as np
from scipy import integrate

import glassgrain
from glassgrain import plot

QUICK = os.environ.get("GLASSGRAIN_QUICK") == "1"
ROOT = pathlib.Path(glassgrain.__file__).resolve().parents[1]
ds = glassgrain.run(ROOT / "protocols" / "aging_glass.toml", engine="master")
x = float(ds.drive[-1]) / 1.0


def pi_limit(ratio):
    lo = ratio / (1.0 + ratio)
    val, _ = integrate.quad(lambda u: (1 - u) ** (x - 1) * u ** (-x), lo, 1.0)
    return np.sin(np.pi * x) / np.pi * val


# %%
for tw in ds.t_w.values:
    c = ds.correlation.sel(t_w=tw).interp(lag=tw)
    print(f"t_w = {tw:8.3g}: Pi(2 t_w, t_w) = {float(c):.4f}   (limit {pi_limit(1.0):.4f})")

# %%
plot.figure(ds, kind="aging").savefig("aging.png", dpi=80)
