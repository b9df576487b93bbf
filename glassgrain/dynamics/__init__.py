"""Dynamics: trap-model families, the event kernel and the master-equation engine."""
