"""Episode ends and per-agent infos shared by every view of the environment.

One definition of how an episode ends and of what ``infos`` hold, so that the
ParallelEnv, the AEC env, the Gymnasium view, the SB3 ``VecEnv`` and the TorchRL
environments report the same thing in the same way.

Episode end
-----------
============  ====  ==========================================================
end reason    code  what happens
============  ====  ==========================================================
``running``   0     the episode goes on
``horizon``   1     the step limit is reached: every agent is *truncated*
                    (``TimeLimit.truncated`` True); a learner bootstraps the
                    value of the last observation
``diverged``  2     a state became non-finite or left ``state_bound``: every
                    agent is *terminated* (``TimeLimit.truncated`` False; the
                    state is frozen at its last finite value) and receives the
                    reward :func:`divergence_reward` (``-reward_clip``, the worst
                    per-step reward); no learner bootstraps a diverged state
============  ====  ==========================================================

Divergence is a termination (docs/model.md §6.4) because the frozen state is not a
state the episode could continue from; the penalty keeps termination unattractive
(every reward is <= 0, so an unpunished termination would be the best return).

Per-agent infos (``info_level="full"``, the default)
-----------------------------------------------------
Every key is present at reset and at every step, with one fixed shape and a
numeric type per key across agents, so clients that stack infos (TorchRL's
``PettingZooWrapper``) can:

========================  ===========  =======================================
key                       type         meaning
========================  ===========  =======================================
``y``                     float        true output y_j = x_{j,1}
``y_ref``                 float        leader output y_r(t)
``tracking_error``        float        y_j - y_r
``u``                     float        command u_j held over the last step
``w``                     float        actuator output w(u_j)
``x``                     (n_max,)     true state, zeros beyond the order n_j
``order``                 int          n_j (``x[:order]`` is the state)
``action_clipped``        bool         the action was outside [-1, 1]
``TimeLimit.truncated``   bool         episode ended at the step limit
``end_reason``            int          code of the table above
========================  ===========  =======================================

At reset, ``TimeLimit.truncated`` and ``end_reason`` repeat how the *previous*
episode of this env ended (False / 0 before the first episode ends). SuperSuit's
auto-reset merges the reset infos over the final step's infos; the repeated values
keep the final step's flags intact, so SB3 bootstraps exactly at the time limit.

``info_level="episode"`` keeps only the last three keys (what learners need);
``info_level="none"`` gives empty dicts.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from masenv.simulator.config import Scenario

__all__ = [
    "END_DIVERGED",
    "END_HORIZON",
    "END_REASONS",
    "END_RUNNING",
    "EPISODE_KEYS",
    "FULL_KEYS",
    "INFO_LEVELS",
    "check_info_level",
    "divergence_reward",
    "end_code",
    "end_reason_name",
]

#: End-reason codes (``info["end_reason"]``).
END_RUNNING = 0
END_HORIZON = 1
END_DIVERGED = 2
#: Name of every code, indexed by the code.
END_REASONS: tuple[str, ...] = ("running", "horizon", "diverged")
#: Keys of ``info_level="episode"``.
EPISODE_KEYS: tuple[str, ...] = ("action_clipped", "TimeLimit.truncated", "end_reason")
#: Keys of ``info_level="full"``, in order.
FULL_KEYS: tuple[str, ...] = (
    "y",
    "y_ref",
    "tracking_error",
    "u",
    "w",
    "x",
    "order",
    *EPISODE_KEYS,
)
#: Accepted values of ``info_level``.
INFO_LEVELS: tuple[str, ...] = ("full", "episode", "none")


def check_info_level(level: Any) -> str:
    """``level`` if it is one of :data:`INFO_LEVELS`, else a named error."""
    if not isinstance(level, str):
        raise TypeError(f"info_level: expected a string, got {type(level).__name__}")
    if level not in INFO_LEVELS:
        raise ValueError(f"info_level: expected one of {INFO_LEVELS}, got {level!r}")
    return level


def end_code(diverged: bool, at_limit: bool) -> int:
    """End-reason code of a step (divergence wins over the step limit)."""
    if diverged:
        return END_DIVERGED
    return END_HORIZON if at_limit else END_RUNNING


def end_reason_name(code: int) -> str:
    """Name of an end-reason code (``"running"``, ``"horizon"``, ``"diverged"``)."""
    return END_REASONS[code]


def divergence_reward(scenario: Scenario) -> float:
    """Reward of every agent on the step its env diverges: ``-reward_clip``."""
    return -float(scenario.reward.reward_clip)


def agent_infos(
    agents: Sequence[str],
    level: str,
    x: np.ndarray,
    u: Sequence[float],
    w: Sequence[float],
    y_ref: float,
    orders: Sequence[int],
    clipped: Sequence[bool],
    truncated: bool,
    code: int,
) -> dict[str, dict[str, Any]]:
    """The per-agent info dicts of one env (see the module table).

    Parameters
    ----------
    agents : sequence of str
        Agent ids, in index order.
    level : str
        One of :data:`INFO_LEVELS`.
    x : ndarray, shape (N, n_max)
        True states (rows become the ``x`` entries: pass a fresh array).
    u, w : sequence of float
        Commands and actuator outputs (N each).
    y_ref : float
        Leader output.
    orders : sequence of int
        Agent orders.
    clipped : sequence of bool
        Per-agent clip flags.
    truncated : bool
        ``TimeLimit.truncated``.
    code : int
        End-reason code.
    """
    if level == "none":
        return {a: {} for a in agents}
    if level == "episode":
        return {
            a: {
                "action_clipped": cl,
                "TimeLimit.truncated": truncated,
                "end_reason": code,
            }
            for a, cl in zip(agents, clipped, strict=True)
        }
    return {
        a: {
            "y": y,
            "y_ref": y_ref,
            "tracking_error": y - y_ref,
            "u": uj,
            "w": wj,
            "x": xj,
            "order": order,
            "action_clipped": cl,
            "TimeLimit.truncated": truncated,
            "end_reason": code,
        }
        for a, y, uj, wj, xj, order, cl in zip(
            agents, x[:, 0].tolist(), u, w, x, orders, clipped,
            strict=True,
        )
    }  # fmt: skip
