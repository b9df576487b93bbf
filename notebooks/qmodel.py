# %% [markdown]
# # Weight distribution in the q-model
#
# Notes, "The Scalar Model I": each grain passes random fractions q of its weight to its
# N lower neighbours. With Edwards' flat measure on the q's, w/<w> tends to the Gamma law
# of parameter N deep in the pile (an exponential tail); with all the weight sent to one
# neighbour (the Takayasu, critical case) the weights are power-law distributed with
# mu = 1/3 in 1+1 dimensions.

# %%
import os
import pathlib

import glassgrain
from glassgrain import plot

QUICK = os.environ.get("GLASSGRAIN_QUICK") == "1"
ROOT = pathlib.Path(glassgrain.__file__).resolve().parents[1]
small = {"model.width": 256, "model.depth": 256, "run.samples": 4} if QUICK else {}
flat_over = dict(small)
if QUICK:
    flat_over["run.observables"] = [{"name": "weight_pdf", "depths": [16, 256], "bins": 40,
                                     "range": [0.0, 6.0], "stride": 8}, "weight_mean"]
flat = glassgrain.run(ROOT / "protocols" / "qmodel_flat.toml", overrides=flat_over)
taka_over = dict(small)
if QUICK:
    taka_over["run.observables"] = [{"name": "weight_pdf", "depths": [256], "bins": 40,
                                     "range": [1.0e-3, 1.0e2], "spacing": "log"},
                                    {"name": "weight_moment", "orders": [2.0]}]
taka = glassgrain.run(ROOT / "protocols" / "qmodel_takayasu.toml", overrides=taka_over)
print("mean weight at the bottom:", float(flat.weight_mean[-1]), "= depth * w0")

# %%
plot.figure(flat).savefig("qmodel_flat.png", dpi=80)
plot.figure(taka).savefig("qmodel_takayasu.png", dpi=80)
