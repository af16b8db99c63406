r"""The designer's actuator inverse in front of a batched core.

A learner with :attr:`masenv.clients.learner_view.LearnerOptions.actuator_inverse` acts
with the *desired actuator output* :math:`u_{j,d}` instead of the motor command;
:class:`InverseStepper` turns it into the motor command with the same identified
compensator the PID baseline and ATCBAIC run (:mod:`controllers.compensator`,
docs/model.md §8.9), built from ``Scenario.nominal[j].actuator`` (what a designer
identified, never the true actuator). The policy still learns the whole feedback
law; the inverse is nominal actuator knowledge every scripted row of the bench
already has, so the comparison stays fair.

Symbol table (per env b, agent j, RL step k):

=========  ================  =========  ====================================
code       symbol            shape      equation
=========  ================  =========  ====================================
``u_d``    u_{j,d}           (B, N)     desired actuator output (the action)
``u``      u_j               (B, N)     sat(B_hat^{-1}[u_d]), (T1.13)
``par``    (m_hat, B_hat)    (N, P)     packed identified inverse per agent
``state``  (u(k-1), w_hat)   (B, N, S)  compensator memory per env and agent
=========  ================  =========  ====================================
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numba import njit

from controllers.compensator import (
    INV_PARAM_SIZE,
    INV_STATE_SIZE,
    compensate,
    inverse_params,
    inverse_reset,
)
from controllers.inverse import EPS_INV, EPS_P_FACTOR
from masenv.simulator.types import BoolArray, FloatArray

__all__ = ["InverseStepper", "apply_inverse"]


@njit(cache=True)
def apply_inverse(
    act: np.ndarray, u_max: float, par: np.ndarray, state: np.ndarray
) -> None:
    r"""Replace the command entry ``act[b, j, 0]`` (in units of ``u_max``) by
    :math:`\operatorname{sat}(\hat{\mathcal{B}}_j^{-1}[u_{max}\,a_{bj}]) / u_{max}`,
    advancing ``state[b, j]`` in place."""
    for b in range(act.shape[0]):
        for j in range(act.shape[1]):
            u = compensate(act[b, j, 0] * u_max, u_max, par[j], 0, state[b, j], 0)
            act[b, j, 0] = u / u_max


class InverseStepper:
    """A batched stepper whose command input is the desired actuator output.

    Parameters
    ----------
    stepper : BatchedCore or agents.residual.HoldCore
        The wrapped stepper (actions ``(B, N, 1 + message_dim)`` in [-1, 1], the
        command entry in units of ``u_max``). Everything but :meth:`reset` and
        :meth:`step` passes through.
    eps_inv : float
        Direction dead-band of the backlash inverse (command units), > 0.

    Notes
    -----
    The direction dead-band is ``eps_inv`` (default
    :data:`controllers.inverse.EPS_INV`, the band of the bundles trained before it
    was an option), the PI regularisation :data:`controllers.inverse.EPS_P_FACTOR`;
    a reset restarts the compensator of the reset envs (u(-1) = 0, w_hat = w_hat(0)).
    """

    #: Read by :class:`masenv.clients.learner_view.LearnerStepper`.
    applies_inverse = True

    def __init__(self, stepper: Any, eps_inv: float = EPS_INV) -> None:
        if not (isinstance(eps_inv, float) and np.isfinite(eps_inv) and eps_inv > 0):
            raise ValueError(f"InverseStepper.eps_inv: a float > 0, got {eps_inv!r}")
        self.stepper = stepper
        scn = stepper.scenario
        self._u_max = float(scn.sim.u_max)
        self._par = np.zeros((scn.size, INV_PARAM_SIZE))
        for j, nom in enumerate(scn.nominal):
            self._par[j] = inverse_params(
                nom.actuator, enabled=True, eps_inv=eps_inv, eps_p_factor=EPS_P_FACTOR
            )
        self._state = np.zeros((stepper.num_envs, scn.size, INV_STATE_SIZE))
        self._restart(range(stepper.num_envs))

    def _restart(self, envs: Sequence[int] | range) -> None:
        for b in envs:
            for j in range(self._par.shape[0]):
                inverse_reset(self._state[b, j], self._par[j])

    def __getattr__(self, name: str) -> Any:
        if name == "stepper":  # not yet set (unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.stepper, name)

    def reset(
        self,
        seeds: Sequence[int | None] | None = None,
        envs: Sequence[int] | None = None,
    ) -> np.ndarray:
        """Reset envs (default all) and their compensators."""
        obs = self.stepper.reset(seeds, envs)
        self._restart(range(self.stepper.num_envs) if envs is None else envs)
        return obs

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, FloatArray, BoolArray]:
        """Map the desired actuator outputs to motor commands, then step."""
        acts = np.array(actions, dtype=np.float64)
        apply_inverse(acts, self._u_max, self._par, self._state)
        return self.stepper.step(acts)
