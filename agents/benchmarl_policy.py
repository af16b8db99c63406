"""BenchMARL policies as bundles: exported from a checkpoint, benched as a row.

A BenchMARL experiment on :class:`masenv.clients.benchmarl_task.ConsensusTask`
trains a policy on the batched env's raw observations
(:class:`masenv.simulator.layout.ObsLayout`, time included) and acts with the env's
own normalised action, i.e. the same inputs and outputs as the plant-rate stepper of
an own-action kind (:class:`agents.plant_rate.HoldCore`). :func:`export_bundle`
turns a checkpoint into a bundle: ``policy.json`` (``"engine": "benchmarl"``, kind
``"mappo"`` or ``"ppo"`` for IPPO) next to a copy of the checkpoint and of
BenchMARL's ``config.pkl`` (the layout ``Experiment.reload_from_file`` reads).
:func:`load_bundle` rebuilds the experiment from them and acts with its policy
deterministically (the distribution's mode), through the
:class:`agents.bundle.Policy` interface, so ``masenv bench --policy DIR`` benches
it.

``config.pkl`` is a pickle (BenchMARL's own format): load bundles you trust only.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch
from benchmarl.experiment import Experiment
from tensordict import TensorDict
from torchrl.envs import ExplorationType, set_exploration_type

from agents.bundle import BUNDLE_VERSION, read_metadata, write_metadata
from agents.policy_input import InputBinding
from masenv import scenarios
from masenv.clients.benchmarl_task import ConsensusTaskClass
from masenv.simulator.config import Scenario, apply_overrides
from masenv.simulator.layout import ObsLayout
from masenv.simulator.types import FloatArray

__all__ = ["ENGINE", "KINDS", "BenchmarlPolicy", "export_bundle", "load_bundle"]

#: The bundle engine name.
ENGINE = "benchmarl"
#: BenchMARL algorithm -> bench row (kind): IPPO is the ``ppo`` row's method.
KINDS: dict[str, str] = {"mappo": "mappo", "ippo": "ppo"}
#: File names inside a bundle (``reload_from_file`` wants the checkpoint one level
#: below ``config.pkl``).
CONFIG_FILE = "config.pkl"
CHECKPOINT_FILE = "checkpoints/checkpoint.pt"


class BenchmarlPolicy:
    """A BenchMARL policy acting on raw observations (B, N, D).

    Parameters
    ----------
    experiment : benchmarl.experiment.Experiment
        A reloaded experiment on a consensus task.
    kind : str
        Bench row (:data:`KINDS`).
    """

    residual: Any = None  # an own-action policy
    period: int | None = None  # the scenario's RL period

    def __init__(self, experiment: Any, kind: str) -> None:
        task = experiment.task
        if not isinstance(task, ConsensusTaskClass):
            raise ValueError(
                f"task: expected a consensus task, got {type(task).__name__}"
            )
        (self.group,) = experiment.group_map
        self.kind = kind
        self.scenario = str(task.config["scenario"])
        spec = experiment.observation_spec[self.group, "observation"]
        self.n_agents, self.obs_dim = (int(s) for s in spec.shape)
        act = experiment.action_spec[self.group, "action"]
        self.action_dim = int(act.shape[-1])
        self.module = experiment.policy

    def check(self, scenario: Scenario) -> None:
        """Raise ``ValueError`` unless agents, observations and actions match."""
        n = len(scenario.agents)
        dim = ObsLayout.for_scenario(scenario).size
        if n != self.n_agents or dim != self.obs_dim:
            raise ValueError(
                f"{self.kind} ({ENGINE}): trained on {self.n_agents} agents with "
                f"{self.obs_dim} observation entries, the scenario has {n} agents "
                f"with {dim}"
            )

    def bind(self, stepper: Any) -> InputBinding:
        """The raw observations themselves (checked first)."""
        self.check(stepper.scenario)
        idx = np.arange(self.obs_dim)
        return InputBinding(size=self.obs_dim, src=idx, dst=idx)

    def act(self, obs: np.ndarray) -> FloatArray:
        """Deterministic actions (B, N, A) in [-1, 1] for observations (B, N, D)."""
        arr = np.asarray(obs, dtype=np.float32)
        want = (self.n_agents, self.obs_dim)
        if arr.ndim != 3 or arr.shape[1:] != want:
            raise ValueError(
                f"obs: expected shape (B, {want[0]}, {want[1]}), got {arr.shape}"
            )
        td = TensorDict(
            {(self.group, "observation"): torch.from_numpy(arr)},
            batch_size=arr.shape[:1],
        )
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            out = self.module(td)[self.group, "action"]
        return np.clip(out.numpy().astype(np.float64), -1.0, 1.0)


def export_bundle(
    checkpoint: str | Path, out: str | Path, cpu_s: float | None = None
) -> Path:
    """Write the bundle of a BenchMARL checkpoint into ``out``.

    Parameters
    ----------
    checkpoint : str or Path
        A ``checkpoints/checkpoint_*.pt`` file of a BenchMARL run directory (its
        ``config.pkl`` two levels up).
    out : str or Path
        Bundle directory (made; an existing bundle there is replaced).
    cpu_s : float, optional
        CPU time of the training run, recorded in the bundle's ``tuning``
        record with the budget the checkpoint counts (env-steps of the batch).

    Raises
    ------
    ValueError
        If the checkpoint or its ``config.pkl`` is missing, or the run is not
        an algorithm of :data:`KINDS` on a consensus task.
    """
    ckpt = Path(checkpoint)
    pickled = ckpt.parent.parent / CONFIG_FILE
    for path in (ckpt, pickled):
        if not path.is_file():
            raise ValueError(f"checkpoint: {path} does not exist")
    experiment = Experiment.reload_from_file(str(ckpt))
    algorithm = experiment.algorithm_name
    if algorithm not in KINDS:
        raise ValueError(
            f"checkpoint: algorithm {algorithm!r} has no bench row "
            f"(known: {list(KINDS)})"
        )
    policy = BenchmarlPolicy(experiment, KINDS[algorithm])
    frames = int(experiment.total_frames)  # env-steps summed over the batch
    config = experiment.task.config
    scn = apply_overrides(scenarios.get(config["scenario"]), config["overrides"])
    env_dt = float(scn.sim.env_dt)
    tuning: dict[str, Any] = {
        "method": f"BenchMARL {algorithm}, last checkpoint, {frames} env-steps",
        "budget_env_s": frames * env_dt,
        "budget_agent_steps": frames * policy.n_agents,
        "selection_seeds": [],
    }
    if cpu_s is not None:
        tuning["cpu_s"] = round(float(cpu_s), 1)
    root = Path(out)
    (root / CHECKPOINT_FILE).parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(pickled, root / CONFIG_FILE)
    shutil.copyfile(ckpt, root / CHECKPOINT_FILE)
    write_metadata(
        root,
        {
            "format": BUNDLE_VERSION,
            "engine": ENGINE,
            "kind": policy.kind,
            "scenario": policy.scenario,
            "algorithm": algorithm,
            "seed": int(experiment.seed),
            "frames": frames,
            "task_config": dict(experiment.task.config),
            "tuning": tuning,
        },
    )
    return root


def load_bundle(path: str | Path) -> BenchmarlPolicy:
    """The registry's loader entry point: the bundle's experiment, reloaded."""
    root, meta = read_metadata(path)
    if meta.get("engine") != ENGINE:
        raise ValueError(
            f"{root}: engine: expected {ENGINE!r}, got {meta.get('engine')!r}"
        )
    ckpt = root / CHECKPOINT_FILE
    if not ckpt.is_file() or not (root / CONFIG_FILE).is_file():
        raise ValueError(f"{root}: missing {CHECKPOINT_FILE} or {CONFIG_FILE}")
    patch = {"loggers": [], "create_json": False, "save_folder": None}
    experiment = Experiment.reload_from_file(str(ckpt), experiment_patch=patch)
    policy = BenchmarlPolicy(experiment, str(meta["kind"]))
    return policy
