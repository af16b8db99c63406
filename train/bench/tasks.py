"""The unit of work of a benchmark and its result, both serialisable.

A :class:`BenchTask` is one controller on one chunk of seeds; its
:attr:`~BenchTask.task_id` (a SHA-256 of its content and the package version) keys
a results store. A :class:`TaskResult` is what running it gives; both round-trip
through JSON exactly.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.rollout import Rollout
from masenv.simulator.config import Scenario, scenario_from_json

__all__ = ["TASK_FORMAT", "BenchTask", "TaskResult"]

#: Version of the task layout (part of every task id).
TASK_FORMAT = 1


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _thaw(value: Any) -> Any:
    if isinstance(value, list):
        return tuple(_thaw(v) for v in value)
    return value


@dataclass(frozen=True, slots=True, kw_only=True)
class BenchTask:
    """One controller on one chunk of seeds: the unit of work of a benchmark.

    Attributes
    ----------
    scenario_json : str
        The resolved scenario (before the bench's horizon / substeps / jitter) as
        :func:`masenv.simulator.config.scenario_to_json` text.
    controller : str
        Row name: a ``controllers`` registry name or a :data:`LEARNED` kind.
    options : tuple of (str, value)
        Controller parameter overrides, sorted by name.
    policy : str or None
        Policy bundle directory of a learned row.
    policy_digest : str or None
        SHA-256 of the bundle's files (checked again by :func:`run_task`).
    seeds : tuple of int
        The seeds of this chunk (env b gets ``seeds[b]``).
    horizon : float
        Episode length (s).
    window : tuple of float
        Steady-state window of the metrics (s).
    x0_std : float
        Initial-state jitter.
    record : bool
        Keep the trajectory of ``seeds[0]`` (the figures' seed).
    task_id : str
        SHA-256 (first 24 hex digits) of all the above, the package version and
        :data:`TASK_FORMAT`; ``policy`` enters only through its digest.
    """

    scenario_json: str
    controller: str
    options: tuple[tuple[str, Any], ...] = ()
    policy: str | None = None
    policy_digest: str | None = None
    seeds: tuple[int, ...]
    horizon: float
    window: tuple[float, float]
    x0_std: float
    record: bool = False
    task_id: str = field(init=False, default="")

    def __post_init__(self) -> None:
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        object.__setattr__(self, "window", tuple(float(v) for v in self.window))
        object.__setattr__(self, "options", tuple(sorted(self.options)))
        object.__setattr__(self, "task_id", self._digest())

    def _digest(self) -> str:
        from masenv import __version__

        payload = {
            "format": TASK_FORMAT,
            "version": __version__,
            "scenario": _sha256(self.scenario_json),
            "controller": self.controller,
            "options": [[k, v] for k, v in self.options],
            "policy_digest": self.policy_digest,
            "seeds": list(self.seeds),
            "horizon": self.horizon,
            "window": list(self.window),
            "x0_std": self.x0_std,
            "record": self.record,
        }
        return hashlib.sha256(_canonical(payload).encode()).hexdigest()[:24]

    def scenario(self) -> Scenario:
        """The resolved scenario of the task."""
        return _scenario_from_json(self.scenario_json)

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible data (:meth:`from_dict` restores an equal task)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["options"] = [[k, v] for k, v in self.options]
        out["seeds"] = list(self.seeds)
        out["window"] = list(self.window)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> BenchTask:
        """Rebuild a task; raises ``ValueError`` if its ``task_id`` does not match."""
        kwargs = {k: v for k, v in data.items() if k != "task_id"}
        kwargs["options"] = tuple((k, _thaw(v)) for k, v in kwargs.get("options", ()))
        task = cls(**kwargs)
        if "task_id" in data and data["task_id"] != task.task_id:
            raise ValueError(
                f"BenchTask.from_dict: task_id {data['task_id']!r} does not match the "
                f"task's content ({task.task_id!r})"
            )
        return task


@functools.lru_cache(maxsize=16)
def _sha256(text: str) -> str:
    """SHA-256 of a (large, shared) scenario text, once per text per process."""
    return hashlib.sha256(text.encode()).hexdigest()


@functools.lru_cache(maxsize=16)
def _scenario_from_json(text: str) -> Scenario:
    return scenario_from_json(text)


@dataclass(frozen=True, slots=True, kw_only=True)
class TaskResult:
    """What :func:`run_task` returns for one :class:`BenchTask`.

    Attributes
    ----------
    task_id : str
        Id of the task.
    controller : str
        Row name.
    seeds : tuple of int
        The task's seeds, in order.
    metrics : dict of str to ndarray, shape (S, N)
        Per-seed, per-agent metrics (nan for diverged seeds).
    diverged : ndarray of bool, shape (S,)
        Seeds whose state left the bound.
    wall_s : float
        Wall time of the task (s); the only field that differs between two runs.
    trajectory : Rollout or None
        The rollout of ``seeds[0]`` (one seed) if the task recorded it.
    """

    task_id: str
    controller: str
    seeds: tuple[int, ...]
    metrics: dict[str, np.ndarray]
    diverged: np.ndarray
    wall_s: float
    trajectory: Rollout | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible data (floats round-trip exactly; nan stays nan)."""
        traj = None
        if self.trajectory is not None:
            ro = self.trajectory
            traj = {k: getattr(ro, k).tolist() for k in ("t", "y", "y_ref", "u", "w")}
            traj["diverged"] = ro.diverged.tolist()
            traj["wall"] = ro.wall
        return {
            "task_id": self.task_id,
            "controller": self.controller,
            "seeds": list(self.seeds),
            "metrics": {k: v.tolist() for k, v in self.metrics.items()},
            "diverged": self.diverged.tolist(),
            "wall_s": self.wall_s,
            "trajectory": traj,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TaskResult:
        """Inverse of :meth:`to_dict`."""
        traj = data.get("trajectory")
        ro = None
        if traj is not None:
            ro = Rollout(
                **{
                    k: np.asarray(traj[k], dtype=np.float64)
                    for k in ("t", "y", "y_ref", "u", "w")
                },
                diverged=np.asarray(traj["diverged"], dtype=bool),
                wall=float(traj["wall"]),
            )
        return cls(
            task_id=str(data["task_id"]),
            controller=str(data["controller"]),
            seeds=tuple(int(s) for s in data["seeds"]),
            metrics={
                k: np.asarray(v, dtype=np.float64) for k, v in data["metrics"].items()
            },
            diverged=np.asarray(data["diverged"], dtype=bool),
            wall_s=float(data["wall_s"]),
            trajectory=ro,
        )
