"""Statics of granular stress: the scalar q-model family and its continuum limit (notes, "The Scalar Model I/II")."""
