"""The registered models, one module each (see :mod:`glassgrain.registry`).

Each module declares one model kind's :class:`~glassgrain.registry.ModelSpec` and
registers it on import; its engines and figures live in sibling modules that are imported
only when a run or a figure needs them. ``registry.BUILTIN`` lists which module holds which
kind.
"""
