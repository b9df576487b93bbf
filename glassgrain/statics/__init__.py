"""Statics of granular stress: the scalar q-model family and its continuum limit (notes,
"The Scalar Model I/II").

- :mod:`~glassgrain.statics.qmodel`: the transmission laws and :class:`QModel`;
- :mod:`~glassgrain.statics.continuum`: :class:`ScalarContinuum` and :class:`ScalarPile`;
- :mod:`~glassgrain.statics.requests`: how their observables are asked for (from a scene
  or from Python), the options several observables share, ``run.samples``;
- ``qmodel_kernel``, ``continuum_kernel``: the numba kernels, loaded only by a compute.

Each model is a frozen dataclass of its parameters whose ``compute`` returns a
:class:`glassgrain.output.Result`; their registered specs are in :mod:`glassgrain.models`.
"""
