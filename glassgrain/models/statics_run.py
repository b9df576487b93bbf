"""The engines of the statics models, behind their specs: a scene in, the compute object's
:class:`~glassgrain.output.Result` out.

The compute objects (:mod:`glassgrain.statics`) write what a figure needs into the
Result's attributes themselves (the parameters, the reference law of the flat q-model), so
that a Result from a Python call and one from a scene say the same; these functions only
hand them the scene's request.

- ``sampler`` (q-model, continuum model): ``run.samples`` independent realisations of the
  disorder, sample s on the stream ``rng.child_generator(root, s)``;
- ``solver`` (pile): deterministic; ``root`` is not used.

Neither checkpoints (``checkpoint`` is always None).
"""

from __future__ import annotations


def run_sampler(scene, root, progress=None, checkpoint=None):
    """``scene.model.compute`` over ``run.samples`` realisations, reporting each sample."""
    report = None if progress is None else (
        lambda done, total: progress(done / total, f"{scene.kind}: sample {done}/{total}"))
    return scene.model.compute(scene.run.samples, rng=root, observables=scene.save,
                               progress=report)


def run_solver(scene, root, progress=None, checkpoint=None):
    """``scene.model.compute``, deterministic."""
    return scene.model.compute(observables=scene.save)
