"""The simulator floor: configs, kernels, plant, history, communication, core, metrics.

Everything here depends on numpy and numba only (no client framework): the client
adapters in :mod:`masenv.clients` and every layer above build on it.
"""
