# %% [markdown]
# # Logarithmic compaction and the compaction laws
#
# Notes, "Slow compaction" and "Granular dynamics and the trap model": under constant
# tapping the granular trap model has no stationary state (<tau> is infinite) and the
# density creeps up roughly as an inverse logarithm of the number of taps, faster for
# stronger tapping. We run it at several Gamma and fit the laws the experiments use
# (Knight's inverse logarithm, the stretched exponential, the power law, the free-volume
# form), with their uncertainties and an AIC ranking.

# %%
import os
import pathlib

import glassgrain
from glassgrain import fits, plot

QUICK = os.environ.get("GLASSGRAIN_QUICK") == "1"
ROOT = pathlib.Path(glassgrain.__file__).resolve().parents[1]
scene = glassgrain.load_scene(ROOT / "protocols" / "compaction_granular.toml")
end = 1.0e4 if QUICK else 1.0e6
over = {"protocol[0].duration": end, "run.times": {"log": [1.0, end, 41]},
        "run.observables": ["density"]}

# %%
for gamma in (0.7, 1.0, 2.0):
    ds = glassgrain.run(scene, engine="master", overrides={**over, "protocol[0].Gamma": gamma})
    print(f"Gamma = {gamma}: density {float(ds.density[0]):.3f} -> {float(ds.density[-1]):.3f}")

# %% [markdown]
# Fits need noisy data with error bars: a stochastic run with replicas, whose spread gives
# the weights.

# %%
stoch = glassgrain.run(scene, engine="stochastic", replicas=8,
                       subsystems=2_000 if QUICK else 20_000, overrides=over)
results = fits.fit_dataset(stoch, "density", "all")
print(fits.format_table(results))
plot.figure(stoch, kind="compaction").savefig("compaction.png", dpi=80)
