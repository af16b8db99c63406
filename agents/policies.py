"""One loader for every learned policy: ``load_policy(path)``.

A bundle's ``policy.json`` (:mod:`agents.bundle`) names its ``kind`` and the
``engine`` that trained it (none: ``"sb3"``); the learner registry
(:mod:`agents.registry`) says which module loads that kind from that engine
(:class:`agents.sb3_policy.LearnedPolicy` for SB3, the ``rl`` extra;
:class:`agents.rllib_policy.RllibPolicy` for RLlib, the ``ray`` extra). Every
policy acts through the same :class:`~agents.bundle.Policy` interface, which is
all :func:`agents.learned_rollout.rollout_learned` (and so ``masenv bench``) uses.
An engine's module is imported only when a bundle of its own is loaded.
"""

from __future__ import annotations

import importlib
from pathlib import Path

from agents import registry
from agents.bundle import BUNDLE_META, DEFAULT_ENGINE, Policy, read_metadata

__all__ = ["BUNDLE_META", "Policy", "bundle_engine", "load_policy", "read_metadata"]


def bundle_engine(path: str | Path) -> str:
    """The engine named by the bundle at ``path`` (``"sb3"`` when none is named).

    Raises
    ------
    ValueError
        If ``path`` is not a bundle (:func:`agents.bundle.read_metadata`) or names
        an engine no registered learner has.
    """
    root, meta = read_metadata(path)
    engine = meta.get("engine", DEFAULT_ENGINE)
    known = registry.engines()
    if engine not in known:
        raise ValueError(
            f"{root / BUNDLE_META}: engine: unknown {engine!r}; known: "
            f"{', '.join(known)}"
        )
    return str(engine)


def loader_module(path: str | Path) -> str:
    """The module that loads the bundle at ``path`` (from its kind and engine).

    Raises
    ------
    ValueError
        Naming the file and the field: not a bundle, an unknown engine, a
        missing or unknown kind, or a kind that engine does not write.
    """
    engine = bundle_engine(path)
    root, meta = read_metadata(path)
    where = root / BUNDLE_META
    kind = meta.get("kind")
    if not isinstance(kind, str):
        raise ValueError(f"{where}: missing field 'kind' (a registered kind)")
    try:
        return registry.get(kind).loader(engine)
    except ValueError as exc:
        raise ValueError(f"{where}: field 'kind': {exc}") from None


def load_policy(path: str | Path) -> Policy:
    """Load the learned policy at ``path`` with the module its kind and engine name.

    Parameters
    ----------
    path : str or Path
        A bundle directory (or a file inside it).

    Returns
    -------
    Policy
        What the loader module's ``load_bundle(path)`` returns.
    """
    module = importlib.import_module(loader_module(path))
    policy: Policy = module.load_bundle(path)
    return policy
