"""BenchMARL glue: the batched TorchRL env as a BenchMARL task.

:class:`ConsensusTask` lists the scenarios as a BenchMARL task enum (one member per
scenario name, ``-`` written ``_``: ``ConsensusTask.NO_DELAY`` is ``"no-delay"``);
``ConsensusTask.DEFAULT.get_task()`` gives a :class:`ConsensusTaskClass`, which
builds :class:`~masenv.clients.torchrl_env.ConsensusTorchRLEnv` (B envs in one
compiled call) for BenchMARL's ``Experiment``: every BenchMARL algorithm for
continuous actions (MAPPO, IPPO, MASAC, ISAC, MADDPG, IDDPG) then runs unchanged.
MAPPO's centralised critic reads the env's global ``state``; the per-agent infos
are BenchMARL's ``info`` entries (logged, never fed to the models).

This is the only module of ``masenv`` that imports BenchMARL (the ``benchmarl``
extra, which resolves torchrl and tensordict 0.11: BenchMARL 1.5.2 needs
torchrl < 0.12).

Task configuration (``get_task(config={...})``; every key optional):

==================  =========================================================
key                 meaning
==================  =========================================================
``scenario``        scenario name (default: the member's own scenario)
``max_steps``       steps until truncation, also BenchMARL's evaluation length
                    (default: the scenario horizon)
``info_level``      ``"full"``, ``"episode"`` (default) or ``"none"``
``reward_scale``    the reward BenchMARL sees is the env reward times this
                    (default 1.0: the raw reward)
``overrides``       a mapping of scenario overrides (see
                    :func:`masenv.simulator.config.apply_overrides`)
==================  =========================================================

Bad configurations raise ``ValueError``/``TypeError`` naming the key when the task
is made, before BenchMARL builds anything.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from benchmarl.algorithms import algorithm_config_registry
from benchmarl.environments.common import Task, TaskClass
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models import MlpConfig
from torchrl.data import Composite
from torchrl.envs import EnvBase, RewardScaling, Transform

from masenv import scenarios
from masenv.clients.infos import check_info_level
from masenv.clients.torchrl_env import ConsensusTorchRLEnv
from masenv.simulator import validation as V
from masenv.simulator.config import apply_overrides

__all__ = [
    "ENV_NAME",
    "ConsensusTask",
    "ConsensusTaskClass",
    "check_task_config",
    "experiment_config",
    "make_experiment",
]

#: BenchMARL's name of the environment (its output folders and logs use it).
ENV_NAME = "masenv"

#: Where this module's experiments depart from BenchMARL's YAML defaults: CSV logs
#: only (its default also logs to wandb, which the extra does not install), no
#: rendering (the batched env has none) and a checkpoint at the end.
EXPERIMENT_DEFAULTS: dict[str, Any] = {
    "loggers": ["csv"],
    "render": False,
    "checkpoint_at_end": True,
}

#: The config keys a task accepts, with their defaults (None: the scenario's own).
TASK_DEFAULTS: dict[str, Any] = {
    "scenario": None,
    "max_steps": None,
    "info_level": "episode",
    "reward_scale": 1.0,
    "overrides": {},
}


def scenario_of(task_name: str) -> str:
    """The scenario name of a task enum member name (``NO_DELAY`` -> ``no-delay``)."""
    return task_name.lower().replace("_", "-")


def check_task_config(name: str, config: Mapping[str, Any] | None) -> dict[str, Any]:
    """The full, validated configuration of task ``name``.

    Parameters
    ----------
    name : str
        Task (enum member) name; its scenario is the default ``scenario``.
    config : mapping or None
        Keys of :data:`TASK_DEFAULTS`; missing keys take their defaults.

    Returns
    -------
    dict
        Every key of :data:`TASK_DEFAULTS`, ``scenario`` a known scenario name.

    Raises
    ------
    TypeError, ValueError
        Naming the key that is unknown or holds a bad value.
    """
    if config is None:
        config = {}
    if not isinstance(config, Mapping):
        raise TypeError(f"config: expected a mapping, got {type(config).__name__}")
    unknown = sorted(set(config) - set(TASK_DEFAULTS))
    if unknown:
        known = sorted(TASK_DEFAULTS)
        raise ValueError(f"config: unknown key(s) {unknown}; expected some of {known}")
    out = {**copy.deepcopy(TASK_DEFAULTS), **copy.deepcopy(dict(config))}
    if out["scenario"] is None:
        out["scenario"] = scenario_of(name)
    if not isinstance(out["scenario"], str):
        raise TypeError(
            f"scenario: expected a scenario name, got {type(out['scenario']).__name__}"
        )
    if out["scenario"] not in scenarios.names():
        raise ValueError(
            f"scenario: unknown scenario {out['scenario']!r}; "
            f"expected one of {scenarios.names()}"
        )
    if out["max_steps"] is not None:
        out["max_steps"] = V.check_int(out["max_steps"], "max_steps", lo=1)
    out["info_level"] = check_info_level(out["info_level"])
    out["reward_scale"] = V.check_real(
        out["reward_scale"], "reward_scale", lo=0.0, lo_open=True
    )
    if not isinstance(out["overrides"], Mapping):
        raise TypeError(
            f"overrides: expected a mapping, got {type(out['overrides']).__name__}"
        )
    out["overrides"] = dict(out["overrides"])
    # the env applies them again; applying them here names a bad one now
    apply_overrides(scenarios.get(out["scenario"]), out["overrides"])
    return out


class ConsensusTaskClass(TaskClass):
    """A scenario as a BenchMARL task over :class:`ConsensusTorchRLEnv`.

    Parameters
    ----------
    name : str
        Task name (an enum member name of :class:`ConsensusTask`).
    config : dict or None
        Task configuration (module notes); validated here, so a bad one fails
        before BenchMARL builds an experiment.
    """

    def __init__(self, name: str, config: dict[str, Any] | None) -> None:
        super().__init__(name=name, config=check_task_config(name, config))

    def get_env_fun(
        self,
        num_envs: int,
        continuous_actions: bool,
        seed: int | None,
        device: Any,
    ) -> Callable[[], EnvBase]:
        """A factory of the batched env with ``num_envs`` copies, seeded by ``seed``."""
        if not continuous_actions:
            raise ValueError(
                "continuous_actions: the consensus task has continuous actions only"
            )
        config = copy.deepcopy(self.config)

        def make() -> EnvBase:
            env = ConsensusTorchRLEnv(
                config["scenario"],
                num_envs=num_envs,
                max_steps=config["max_steps"],
                info_level=config["info_level"],
                device=device,
                **config["overrides"],
            )
            if seed is not None:
                env.set_seed(seed)
            return env

        return make

    def supports_continuous_actions(self) -> bool:
        """True: actions are normalised commands in [-1, 1]."""
        return True

    def supports_discrete_actions(self) -> bool:
        """False."""
        return False

    def max_steps(self, env: EnvBase) -> int:
        """Steps of an episode (the env's truncation step)."""
        return int(env.max_steps)

    def has_render(self, env: EnvBase) -> bool:
        """False: the batched env does not render."""
        return False

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        """The one agent group and its agents."""
        return {group: list(agents) for group, agents in env.group_map.items()}

    def _observations(self, env: EnvBase) -> Composite:
        return env.full_observation_spec_unbatched.clone()

    def observation_spec(self, env: EnvBase) -> Composite:
        """The per-agent observations only (what the models read)."""
        spec = self._observations(env)
        del spec["state"]
        for group in self.group_map(env):
            if "info" in spec[group]:
                del spec[(group, "info")]
        return spec

    def info_spec(self, env: EnvBase) -> Composite | None:
        """The per-agent infos, or None at ``info_level="none"``."""
        spec = self._observations(env)
        del spec["state"]
        for group in self.group_map(env):
            del spec[(group, "observation")]
            if "info" not in spec[group]:
                return None
        return spec

    def state_spec(self, env: EnvBase) -> Composite | None:
        """The global ``state`` (MAPPO's critic input)."""
        return Composite({"state": self._observations(env)["state"]})

    def action_spec(self, env: EnvBase) -> Composite:
        """The normalised commands of the group."""
        return env.full_action_spec_unbatched.clone()

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        """None: every action is allowed."""
        return None

    def get_env_transforms(self, env: EnvBase) -> list[Transform]:
        """The reward scaling of ``reward_scale`` (none at 1.0)."""
        scale = self.config["reward_scale"]
        if scale == 1.0:
            return []
        keys = [(group, "reward") for group in self.group_map(env)]
        return [RewardScaling(loc=0.0, scale=scale, in_keys=keys)]

    @staticmethod
    def env_name() -> str:
        """BenchMARL's name of the environment (:data:`ENV_NAME`)."""
        return ENV_NAME


class ConsensusTask(Task):
    """The built-in scenarios as BenchMARL tasks (``-`` in a name written ``_``).

    ``ConsensusTask.DEFAULT.get_task()`` is the ``default`` scenario with the
    defaults of :data:`TASK_DEFAULTS`; ``get_task(config={...})`` changes them (a
    ``scenario`` key runs any registered scenario, e.g. one of your own).
    """

    DEFAULT = None
    NO_DELAY = None
    NO_BACKLASH = None
    NOMINAL = None
    PI_ACTUATOR = None
    COMM_DELAY = None
    HOMOGENEOUS = None
    BACKLASH_MISMATCH = None
    LARGE_20 = None
    LARGE_100 = None
    BACKLASH_WIDE_DRIFT = None
    BACKLASH_ASYM = None
    BACKLASH_UNKNOWN = None
    BACKLASH_PI_MISMATCH = None

    @staticmethod
    def associated_class() -> type[TaskClass]:
        """:class:`ConsensusTaskClass`."""
        return ConsensusTaskClass

    def get_from_yaml(self, path: str | None = None) -> TaskClass:
        """The task with the defaults of :data:`TASK_DEFAULTS` (or a YAML file's).

        BenchMARL keeps its tasks' YAML files in its own package; this task's
        defaults live here instead, so without ``path`` no file is read.
        """
        if path is None:
            return self.get_task(config={})
        return super().get_from_yaml(path)


def experiment_config(**fields: Any) -> ExperimentConfig:
    """BenchMARL's default experiment configuration, changed by ``fields``.

    Starts from BenchMARL's ``base_experiment.yaml``, then
    :data:`EXPERIMENT_DEFAULTS`, then ``fields`` (any ``ExperimentConfig`` field,
    e.g. ``max_n_frames=60_000, save_folder="results/benchmarl"``).

    Raises
    ------
    ValueError
        Naming a field ``ExperimentConfig`` does not have.
    """
    config = ExperimentConfig.get_from_yaml()
    unknown = sorted(k for k in fields if not hasattr(config, k))
    if unknown:
        raise ValueError(f"experiment_config: unknown field(s) {unknown}")
    for key, value in {**EXPERIMENT_DEFAULTS, **fields}.items():
        setattr(config, key, value)
    return config


def make_experiment(
    algorithm: str = "mappo",
    task: TaskClass | None = None,
    *,
    seed: int = 0,
    hidden: tuple[int, ...] = (256, 256),
    algorithm_fields: Mapping[str, Any] | None = None,
    **fields: Any,
) -> Experiment:
    """A BenchMARL experiment of ``algorithm`` on a consensus task.

    Parameters
    ----------
    algorithm : str, default "mappo"
        A BenchMARL algorithm for continuous actions (``"mappo"``, ``"ippo"``,
        ``"masac"``, ``"isac"``, ``"maddpg"``, ``"iddpg"``), with its YAML defaults.
    task : TaskClass, optional
        Default ``ConsensusTask.DEFAULT.get_task()``.
    seed : int, default 0
        The experiment's seed (torch, and the envs through :meth:`set_seed`).
    hidden : tuple of int, default (256, 256)
        Hidden layer widths of the policy and critic MLPs.
    algorithm_fields : mapping, optional
        Fields of the algorithm's BenchMARL config that replace its YAML
        defaults, e.g. ``{"scale_mapping": "biased_softplus_0.2"}`` (the initial
        exploration std of MAPPO/IPPO; README, "Scales that learn").
    **fields
        :func:`experiment_config` fields; a ``save_folder`` that does not exist
        is made.

    Returns
    -------
    benchmarl.experiment.Experiment
        Built (its envs made); ``.run()`` trains it.

    Raises
    ------
    ValueError
        Naming ``algorithm``, ``hidden``, or an algorithm or experiment field
        that is not known or not valid, before anything is built.
    """
    continuous = ("mappo", "ippo", "masac", "isac", "maddpg", "iddpg")
    if algorithm not in continuous:
        raise ValueError(
            f"algorithm: expected one of {list(continuous)}, got {algorithm!r}"
        )
    seed = V.check_int(seed, "seed", 0, V.MAX_SEED)
    if not isinstance(hidden, tuple) or not hidden:
        raise TypeError(f"hidden: expected a non-empty tuple of ints, got {hidden!r}")
    widths = [V.check_int(h, f"hidden[{k}]", lo=1) for k, h in enumerate(hidden)]
    config = experiment_config(**fields)
    algo = algorithm_config_registry[algorithm].get_from_yaml()
    extra = dict(algorithm_fields or {})
    unknown = sorted(k for k in extra if not hasattr(algo, k))
    if unknown:
        raise ValueError(f"algorithm_fields: unknown field(s) {unknown} of {algorithm}")
    for key, value in extra.items():
        setattr(algo, key, value)
    if task is None:
        task = ConsensusTaskClass("DEFAULT", {})  # ConsensusTask.DEFAULT.get_task()
    if not isinstance(task, ConsensusTaskClass):
        raise TypeError(
            f"task: expected a ConsensusTaskClass, got {type(task).__name__}"
        )
    model = MlpConfig.get_from_yaml()
    model.num_cells = widths
    if config.save_folder is not None:  # BenchMARL makes only the run's own folder
        Path(config.save_folder).mkdir(parents=True, exist_ok=True)
    return Experiment(
        task=task,
        algorithm_config=algo,
        model_config=model,
        critic_model_config=copy.deepcopy(model),
        seed=seed,
        config=config,
    )
