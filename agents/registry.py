"""The learner registry: one entry per learned-policy kind, read by train and bench.

Every place that needs to know which learners exist reads :data:`LEARNERS`:
``masenv train`` (the accepted kinds, their defaults, the engine they train on),
``masenv bench`` (its learned rows, :data:`BENCH_ROWS`), :func:`agents.policies.
load_policy` (the module that loads a bundle of a kind and engine) and the loaders
themselves (the SB3 model class, the stepper a kind acts on). Nothing here imports
an engine: the entries name modules and classes as strings.

Adding a learner
----------------
A new learner is one module plus one line here:

1. its module (e.g. ``agents/my_learner.py``) provides ``load_bundle(path) ->
   Policy`` for its bundles (:mod:`agents.bundle`) and whatever builds its model;
   an SB3 learner reuses :mod:`agents.sb3_policy` (name its SB3 class in
   ``algorithm``) and needs no loader of its own;
2. one :class:`Learner` line in :data:`LEARNERS` names the bundle kind, the
   ``masenv train`` name, the family, the loader module of each engine and the
   training defaults.

``masenv train`` then accepts the ``command`` name, ``masenv bench`` gets the
``kind`` row (and its ``variants``), and :func:`agents.policies.load_policy`
loads its bundles; ``tests/agents/test_registry.py`` registers a fake kind and
checks exactly that. A learner on a new *training engine* also needs that
engine's trainer in ``train.learn.command.TRAINERS``.

Families: ``scratch`` acts with the env's own action (command and message) held
over the RL period (:class:`agents.plant_rate.HoldCore`); ``residual`` adds a
correction to a base controller running inside the step
(:class:`agents.residual.ResidualCore`); ``imitation`` learns the env's own action
from a teacher's demonstrations (acts like ``scratch``).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import overload

__all__ = [
    "BENCH_ROWS",
    "FAMILIES",
    "LEARNERS",
    "SELECT_RULES",
    "Learner",
    "bench_rows",
    "by_command",
    "commands",
    "engines",
    "get",
    "kinds",
]

#: How a learner acts (see the module docstring).
FAMILIES: tuple[str, ...] = ("scratch", "residual", "imitation")
#: Families that act with the env's own action (command and message).
OWN_ACTION: tuple[str, ...] = ("scratch", "imitation")
#: Model-selection rules of ``masenv train`` (``TrainConfig.select``).
SELECT_RULES: tuple[str, ...] = ("best", "best-tv", "last")
#: Loader modules of the engines the project ships (SB3, RLlib and linear bundles).
SB3_LOADER = "agents.sb3_policy"
RLLIB_LOADER = "agents.rllib_policy"
#: Loader module of the batched trainer's torch actors (train.learn.batched_ppo).
TORCH_LOADER = "agents.torch_policy"
#: Loader module of BenchMARL's IPPO/MAPPO checkpoints (the benchmarl extra).
BENCHMARL_LOADER = "agents.benchmarl_policy"
#: Loader module of the numpy linear policies (ARS).
LINEAR_LOADER = "agents.linear_policy"


def _name(owner: str, field: str, value: object) -> None:
    if not isinstance(value, str) or not value or value != value.strip():
        raise ValueError(f"{owner}.{field}: expected a non-empty name, got {value!r}")


@dataclass(frozen=True, slots=True, kw_only=True)
class Learner:
    """One learned-policy kind.

    Parameters
    ----------
    kind : str
        Bundle kind (the ``kind`` field of ``policy.json``) and bench row name.
    command : str
        Its name in ``masenv train KIND`` (``TrainConfig.kind``).
    family : str
        One of :data:`FAMILIES`.
    loaders : tuple of (str, str)
        ``(engine, module)`` pairs: the module whose ``load_bundle(path)`` reads a
        bundle of this kind written by that engine. The first engine is the one
        ``masenv train`` uses unless ``--engine`` says otherwise.
    algorithm : str
        Model class of an SB3 bundle's ``model.zip`` (``stable_baselines3.<name>``);
        it also selects the hyper-parameter section of ``TrainConfig`` (``PPO``:
        ``ppo.*``, ``SAC``: ``sac.*``).
    central_critic : bool
        The critic also reads the global state (:mod:`agents.mappo`).
    gamma : float
        Discount when the hyper-parameter section leaves ``gamma`` unset.
    log_std_init : float
        Initial log-std of the Gaussian policy when unset.
    critic_warmup : int
        PPO rollouts that train the critic alone first when unset.
    select : str
        Model-selection rule when ``TrainConfig.select`` is unset
        (:data:`SELECT_RULES`).
    variants : tuple of str
        Further bench rows filled by bundles of this kind (e.g. a residual on
        the uncompensated base controller).
    """

    kind: str
    command: str
    family: str
    loaders: tuple[tuple[str, str], ...]
    algorithm: str = "PPO"
    central_critic: bool = False
    gamma: float = 0.99
    log_std_init: float = 0.0
    critic_warmup: int = 0
    select: str = "best"
    variants: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        o = "Learner"
        for name in ("kind", "command", "algorithm"):
            _name(o, name, getattr(self, name))
        if self.family not in FAMILIES:
            raise ValueError(f"{o}.family: one of {FAMILIES}, got {self.family!r}")
        loaders = tuple(tuple(p) for p in self.loaders)
        if not loaders or any(len(p) != 2 for p in loaders):
            raise ValueError(f"{o}.loaders: needs (engine, module) pairs")
        for engine, module in loaders:
            _name(o, "loaders", engine)
            _name(o, "loaders", module)
        if len({e for e, _ in loaders}) != len(loaders):
            raise ValueError(f"{o}.loaders: an engine is listed twice")
        object.__setattr__(self, "loaders", loaders)
        if not 0 < self.gamma <= 1:
            raise ValueError(f"{o}.gamma: in (0, 1], got {self.gamma!r}")
        if isinstance(self.critic_warmup, bool) or self.critic_warmup < 0:
            raise ValueError(f"{o}.critic_warmup: an int >= 0")
        if self.select not in SELECT_RULES:
            raise ValueError(f"{o}.select: one of {SELECT_RULES}, got {self.select!r}")
        variants = tuple(self.variants)
        for v in variants:
            _name(o, "variants", v)
        object.__setattr__(self, "variants", variants)

    @property
    def engines(self) -> tuple[str, ...]:
        """Engines that write bundles of this kind (the default first)."""
        return tuple(e for e, _ in self.loaders)

    @property
    def acts_on_env_action(self) -> bool:
        """True if the policy outputs the env's own action (not a residual)."""
        return self.family in OWN_ACTION

    @property
    def is_residual(self) -> bool:
        """True for a correction on top of a base controller."""
        return self.family == "residual"

    def loader(self, engine: str) -> str:
        """The module that loads this kind's bundles written by ``engine``.

        Raises
        ------
        ValueError
            If no engine of that name writes this kind.
        """
        for e, module in self.loaders:
            if e == engine:
                return module
        raise ValueError(
            f"kind {self.kind!r} has no {engine!r} bundles (engines: "
            f"{', '.join(self.engines)})"
        )


#: The registry, by bundle kind, in bench-row order (one line per learner).
LEARNERS: dict[str, Learner] = {
    learner.kind: learner
    for learner in (
        # PPO from scratch, one shared network (IPPO-style); also the RLlib kind.
        # The batched torch trainer first: ``masenv train ppo`` runs its recipe
        Learner(
            kind="ppo",
            command="ppo",
            family="scratch",
            loaders=(
                ("torch", TORCH_LOADER),
                ("sb3", SB3_LOADER),
                ("rllib", RLLIB_LOADER),
                ("benchmarl", BENCHMARL_LOADER),
            ),
        ),
        # PPO residual on ATCBAIC/PID: gamma 0.995 (4 s) because the residual acts
        # through the base controller's adaptation and its neighbours over
        # seconds (with 0.99 validation RMS rose from 17.3 to 29.9 mm in 1M
        # steps); log-std -2.5 (std 0.08 of beta): small exploration against the
        # base command; two critic-only rollouts learn the base controller's
        # value before the actor moves (residual policy learning); selection
        # bounded in TV(u), whose first evaluation is the base controller itself
        Learner(
            kind="ppo-residual",
            command="residual",
            family="residual",
            loaders=(("sb3", SB3_LOADER),),
            gamma=0.995,
            log_std_init=-2.5,
            critic_warmup=2,
            select="best-tv",
            variants=("ppo-residual-nocomp",),
        ),
        # SAC from scratch, one shared actor and twin critic (ISAC-style)
        Learner(
            kind="sac",
            command="sac",
            family="scratch",
            loaders=(("sb3", SB3_LOADER),),
            algorithm="SAC",
            log_std_init=-1.0,
        ),
        # PPO with a centralised critic (MAPPO-style, agents.mappo)
        Learner(
            kind="mappo",
            command="mappo",
            family="scratch",
            loaders=(
                ("sb3", SB3_LOADER),
                ("torch", TORCH_LOADER),
                ("benchmarl", BENCHMARL_LOADER),
            ),
            central_critic=True,
        ),
        # Augmented Random Search over a linear per-kind policy (numpy only; its
        # trainer is train.learn.ars, its bundles agents.linear_policy)
        Learner(
            kind="ars",
            command="ars",
            family="scratch",
            loaders=(("linear", LINEAR_LOADER),),
        ),
    )
}


def get(kind: str) -> Learner:
    """The entry of bundle kind ``kind``.

    Raises
    ------
    ValueError
        Naming the kind and the known ones.
    """
    if kind not in LEARNERS:
        raise ValueError(
            f"unknown policy kind {kind!r}; expected one of {tuple(LEARNERS)}"
        )
    return LEARNERS[kind]


def by_command(command: str) -> Learner:
    """The entry ``masenv train`` calls ``command``.

    Raises
    ------
    ValueError
        Naming the command and the known ones.
    """
    for learner in LEARNERS.values():
        if learner.command == command:
            return learner
    raise ValueError(f"unknown learner {command!r}; expected one of {commands()}")


def kinds(engine: str | None = None) -> tuple[str, ...]:
    """Bundle kinds (those ``engine`` writes, if given), in registry order."""
    return tuple(
        k for k, e in LEARNERS.items() if engine is None or engine in e.engines
    )


def commands() -> tuple[str, ...]:
    """``masenv train`` names, in registry order."""
    return tuple(e.command for e in LEARNERS.values())


def engines() -> tuple[str, ...]:
    """Every engine some learner names, in first-seen order."""
    out: dict[str, None] = {}
    for learner in LEARNERS.values():
        out.update(dict.fromkeys(learner.engines))
    return tuple(out)


def bench_rows() -> tuple[str, ...]:
    """The bench's learned rows: each kind followed by its variants."""
    return tuple(r for e in LEARNERS.values() for r in (e.kind, *e.variants))


class _BenchRows(Sequence[str]):
    """:func:`bench_rows` as a sequence that reads the registry on every use, so
    a module-level ``LEARNED = BENCH_ROWS`` sees kinds registered later."""

    @overload
    def __getitem__(self, index: int) -> str: ...

    @overload
    def __getitem__(self, index: slice) -> Sequence[str]: ...

    def __getitem__(self, index: int | slice) -> str | Sequence[str]:
        return bench_rows()[index]

    def __len__(self) -> int:
        return len(bench_rows())

    def __iter__(self) -> Iterator[str]:
        return iter(bench_rows())

    def __contains__(self, value: object) -> bool:
        return value in bench_rows()

    def __repr__(self) -> str:
        return repr(bench_rows())


#: Live view of :func:`bench_rows` (what ``train.bench`` calls ``LEARNED``).
BENCH_ROWS: Sequence[str] = _BenchRows()
