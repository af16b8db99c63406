"""Learned-policy bundles of the bench: which rows exist, where they ship, loading.

A learned row's name is the kind stored in its bundle (:func:`learned_row`). A
bundle is loaded (and its digest taken) before any simulation; a task carries the
digest, and :func:`load_cached` loads each bundle content once per process.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path
from typing import Any

from agents import registry
from masenv import scenarios
from masenv.simulator.config import Scenario
from train.bench.settings import BenchConfig, BenchError

__all__ = [
    "LEARNED",
    "MODELS_DIR",
    "available_learned",
    "bundle_digest",
    "check_fits",
    "learned_bundle",
    "learned_row",
    "load_cached",
    "load_checked",
    "policy_path",
]

#: Rows filled by learned policies, loaded from :data:`MODELS_DIR` (the row of a
#: bundle is its kind, ``ppo-residual-nocomp`` for a residual on the uncompensated
#: base: :func:`learned_row`).
LEARNED = registry.BENCH_ROWS
#: Shipped trained policies: ``models/<scenario>/<kind>/``.
MODELS_DIR = Path(__file__).resolve().parents[2] / "models"


def policy_path(scenario: str, kind: str) -> Path:
    """Where the shipped policy of ``kind`` for ``scenario`` lives."""
    return MODELS_DIR / scenario / kind


def available_learned(scenario: str | Scenario) -> tuple[str, ...]:
    """Learned rows with a shipped policy for a *registered* scenario name (and the
    ``rl`` extra); none for scenario files or objects."""
    if not isinstance(scenario, str) or scenario not in scenarios.names():
        return ()
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        return ()
    return tuple(k for k in LEARNED if policy_path(scenario, k).exists())


def learned_row(pol: Any) -> str:
    """The bench row of a loaded policy: its kind, or ``ppo-residual-nocomp`` for a
    residual whose base controller has ``backlash_compensation=False``."""
    kind = str(pol.kind)
    res = getattr(pol, "residual", None)
    nocomp = res is not None and res.base_options.get("backlash_compensation") is False
    return "ppo-residual-nocomp" if kind == "ppo-residual" and nocomp else kind


def _bundle_dir(path: str | Path) -> Path:
    root = Path(path)
    return root.parent if root.is_file() else root


def bundle_digest(path: str | Path) -> str:
    """SHA-256 over the names and contents of a bundle's regular files."""
    root = _bundle_dir(path)
    h = hashlib.sha256()
    for p in sorted(q for q in root.iterdir() if q.is_file()):
        h.update(p.name.encode() + b"\0")
        h.update(p.read_bytes())
    return h.hexdigest()


@functools.lru_cache(maxsize=8)
def load_cached(path: str, digest: str) -> Any:
    """Load (once per process and bundle content) a learned policy bundle."""
    del digest  # part of the cache key only
    from agents.policies import load_policy

    return load_policy(path)


def load_checked(path: str | Path, option: str = "--policy") -> tuple[Any, str]:
    """Load a policy bundle before any simulation; return it and its digest.

    Any failure (missing files, truncated zip, bad metadata) becomes a
    :class:`BenchError` naming the path, so the CLI prints one line.
    """
    root = _bundle_dir(path)
    if not root.is_dir():
        raise BenchError(
            f"{path}: no policy bundle there (train one: masenv train)", option
        )
    try:
        digest = bundle_digest(root)
        return load_cached(str(root.resolve()), digest), digest
    except ImportError as exc:
        raise BenchError(
            f"{path}: learned policies need the 'rl' extra ({exc})", option
        ) from None
    except Exception as exc:  # an untrusted file: report any failure as one line
        raise BenchError(
            f"{path}: not a loadable policy bundle ({type(exc).__name__}: {exc})",
            option,
        ) from None


def learned_bundle(cfg: BenchConfig, kind: str, base: Scenario) -> tuple[str, str]:
    """The bundle directory and digest of learned row ``kind`` of ``cfg``.

    A ``--policy`` bundle of that row, else the shipped one of a registered
    scenario; a :class:`BenchError` if there is none or it holds another row.
    """
    if kind in cfg.policies:
        path = Path(cfg.policies[kind])
    elif isinstance(cfg.scenario, str) and cfg.scenario in scenarios.names():
        path = policy_path(cfg.scenario, kind)
    else:
        raise BenchError(
            f"{kind}: no shipped policy for scenario {base.name!r}; pass a bundle",
            "--policy",
        )
    pol, digest = load_checked(path)
    if learned_row(pol) != kind:
        raise BenchError(
            f"{path} holds a {learned_row(pol)!r} policy, not {kind!r}", "--policy"
        )
    check_fits(pol, path, cfg, base)
    return str(_bundle_dir(path).resolve()), digest


def check_fits(pol: Any, path: str | Path, cfg: BenchConfig, base: Scenario) -> None:
    """Refuse, before any row is simulated, a policy that cannot act on ``base``.

    The checks the rollout would make first (agent kinds, in-neighbours it reads,
    action size, the recorded RL period, a residual's engage time against the
    horizon: the rollout's stepper is built for one env, never stepped) run here,
    on the scenario the row will run on, so a misfit bundle stops the run before
    the scripted rows, with a :class:`BenchError` naming ``--policy`` and the
    bundle.
    """
    from agents.learned_rollout import eval_scenario, learner_view, make_stepper

    try:
        scn = eval_scenario(base, cfg.horizon, cfg.x0_std, pol.period)
        pol.check(scn)
        # what the rollout builds first (one env, nothing stepped): a residual's
        # engage time against the horizon, the view's options, the input binding
        stepper = make_stepper(pol.kind, scn, 1, pol.residual)
        pol.bind(learner_view(stepper, getattr(pol, "options", None)))
    except (TypeError, ValueError) as exc:
        raise BenchError(
            f"{path}: cannot act on scenario {base.name!r}: {exc}", "--policy"
        ) from None
