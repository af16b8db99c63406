r"""Actuator compensation shared by every controller: inverse, then saturation.

The second half of (T1.13) in [1]_ (docs/model.md §8.9):

.. math::

    u_j = \operatorname{sat}_{u_{max}}\bigl(\hat{\mathcal{B}}_j^{-1}[u_{j,d}]\bigr),

where :math:`\hat{\mathcal{B}}_j^{-1}` is built from the *identified* actuator of
:class:`masenv.simulator.config.NominalAgent` (never the true one): the discrete
backlash
right-inverse with an internal model for ``backlash``, the analytic
Prandtl-Ishlinskii inverse for ``pi``, the linear-part inverse for ``hysteresis``
and the identity for ``none`` (or when compensation is switched off, baseline (a)
of docs/model.md §9.1). The inverses themselves live in :mod:`controllers.inverse`.
For an identified ``backlash`` the compensator can instead be the *adaptive*
backlash inverse of :mod:`controllers.adaptive_inverse` (Tao-Kokotovic), whose
parameters the controller updates every tick with :func:`adapt`.

Per-agent parameters and state are packed float64 blocks with the fixed offsets
``INV_*`` (parameters) and ``IS_*`` (state) below, so a controller kernel carries one
parameter block and one state block per agent. The kernel functions take the flat
row and the block's offset (``par, p0``), so a kernel makes no array views, and
they are leaves (they pass no array on), see :mod:`controllers.rbf`.

References
----------
.. [1] H. Li, X. Y. Zhang, Z. Li et al., "Adaptive consensus control of heterogeneous
   multi-agent time-delay systems with motor backlash compensator and its
   application", Sci. China Inf. Sci. 69(4):149202, 2026.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from controllers.adaptive_inverse import (
    AI_HI,
    AI_LEAK,
    AI_LO,
    AI_RATE_GAP,
    AI_RATE_M,
    AI_SIZE,
    AI_THETA0,
    MODE_HOLD,
    AdaptiveInverseDesign,
    adaptive_inverse_command,
    adaptive_regressor,
    projected_step,
)
from controllers.inverse import (
    backlash_inverse_command,
    hysteresis_inverse,
    model_backlash_step,
    model_play_step,
    pi_inverse_params,
)
from masenv.simulator.config import MAX_PI_OPERATORS, ActuatorConfig
from masenv.simulator.types import FloatArray

__all__ = [
    "INV_AI",
    "INV_PARAM_SIZE",
    "INV_STATE_SIZE",
    "IS_MODE",
    "IS_THETA",
    "KIND_ADAPTIVE",
    "KIND_BACKLASH",
    "KIND_HYSTERESIS",
    "KIND_NONE",
    "KIND_PI",
    "adapt",
    "compensate",
    "inverse_params",
    "inverse_reset",
]

# : Compensator kinds (same order as :data:`masenv.simulator.config.ACTUATOR_KINDS`),
# then the
#: adaptive backlash inverse (an identified ``backlash`` with online estimation).
KIND_NONE, KIND_BACKLASH, KIND_PI, KIND_HYSTERESIS, KIND_ADAPTIVE = 0, 1, 2, 3, 4
_KINDS = {"none": KIND_NONE, "backlash": KIND_BACKLASH, "pi": KIND_PI}
_KINDS["hysteresis"] = KIND_HYSTERESIS

# parameter block: scalars, then the PI inverse weights and thresholds
INV_KIND = 0  # compensator kind code
INV_M = 1  # identified backlash slope m_hat
INV_BR = 2  # identified right crossing B_r_hat
INV_BL = 3  # identified left crossing B_l_hat
INV_EPS = 4  # direction dead-band eps_inv
INV_W0 = 5  # initial internal model output w_hat(0)
INV_P0 = 6  # PI inverse linear weight p0_hat
INV_C = 7  # PI centre c / hysteresis slope c
INV_NOPS = 8  # number of PI play operators
INV_P = 9  # PI inverse play weights p_hat_i (MAX_PI_OPERATORS)
INV_R = INV_P + MAX_PI_OPERATORS  # PI inverse thresholds r_hat_i
INV_AI = INV_R + MAX_PI_OPERATORS  # adaptive inverse (AI_SIZE, adaptive_inverse.AI_*)
INV_PARAM_SIZE = INV_AI + AI_SIZE

# state block
IS_UPREV = 0  # previous (saturated) command u(k-1)
IS_WHAT = 1  # internal backlash model output w_hat(k-1)
IS_Z = 2  # PI inverse play states (MAX_PI_OPERATORS)
IS_THETA = IS_Z + MAX_PI_OPERATORS  # adaptive inverse estimates theta_hat (3)
IS_MODE = IS_THETA + 3  # adaptive inverse mode of the last tick
INV_STATE_SIZE = IS_MODE + 1


def inverse_params(
    actuator: ActuatorConfig,
    *,
    enabled: bool,
    eps_inv: float,
    eps_p_factor: float,
    adaptive: AdaptiveInverseDesign | None = None,
) -> FloatArray:
    """Pack the compensator of one identified actuator into a parameter block.

    Parameters
    ----------
    actuator : ActuatorConfig
        *Identified* actuator of :class:`masenv.simulator.config.NominalAgent`.
    enabled : bool
        False gives the identity inverse :math:`u = \\operatorname{sat}(u_d)`.
    eps_inv : float
        Direction dead-band of the backlash inverse (docs/model.md §8.9.1).
    eps_p_factor : float
        PI regularisation :math:`\\varepsilon_p / \\hat m` for :math:`p_0 = 0`.
    adaptive : AdaptiveInverseDesign, optional
        Make an identified ``backlash`` inverse adaptive (other kinds keep their
        fixed compensator: the adaptive inverse is a backlash inverse).

    Returns
    -------
    ndarray, shape (INV_PARAM_SIZE,)
        The packed parameter block.
    """
    out = np.zeros(INV_PARAM_SIZE)
    kind = _KINDS[actuator.kind] if enabled else KIND_NONE
    if kind == KIND_BACKLASH and adaptive is not None:
        kind = KIND_ADAPTIVE
        out[INV_AI : INV_AI + AI_SIZE] = adaptive.pack(actuator)
    out[INV_KIND] = kind
    out[INV_EPS] = eps_inv
    if kind in (KIND_BACKLASH, KIND_ADAPTIVE):
        out[INV_M] = actuator.slope
        out[INV_BR] = actuator.gap_right
        out[INV_BL] = actuator.gap_left
        out[INV_W0] = actuator.w0
    elif kind == KIND_PI:
        p0_hat, p_hat, r_hat = pi_inverse_params(
            actuator.pi_p0, actuator.pi_weights, actuator.pi_thresholds, eps_p_factor
        )
        n_ops = p_hat.size
        out[INV_P0] = p0_hat
        out[INV_C] = actuator.pi_center
        out[INV_NOPS] = n_ops
        out[INV_P : INV_P + n_ops] = p_hat
        out[INV_R : INV_R + n_ops] = r_hat
    elif kind == KIND_HYSTERESIS:
        out[INV_C] = actuator.hyst_c
    return out


@njit(cache=True)
def inverse_reset(state: FloatArray, par: FloatArray) -> None:
    """Initial compensator state: u(-1) = 0, w_hat(-1) = w_hat(0), plays at zero.

    The adaptive inverse starts from its identified parameters,
    :math:`\\hat\\theta(0) = \\theta_0`, in mode hold.
    """
    state[:] = 0.0
    state[IS_WHAT] = par[INV_W0]
    if int(par[INV_KIND]) == KIND_ADAPTIVE:
        for r in range(3):
            state[IS_THETA + r] = par[INV_AI + AI_THETA0 + r]
    state[IS_MODE] = MODE_HOLD


# typed up front: callers pass constant offsets, which would otherwise compile one
# specialisation per literal value
@njit("float64(float64, float64, float64[::1], int64, float64[::1], int64)", cache=True)
def compensate(
    u_d: float,
    u_max: float,
    par: FloatArray,
    p0: int,
    state: FloatArray,
    s0: int,
) -> float:
    r"""Motor command from the desired actuator output, second half of (T1.13).

    .. math::

        u = \operatorname{sat}_{u_{max}}\bigl(\hat{\mathcal{B}}^{-1}[u_d]\bigr)

    Implements Eq. (T1.13) of [1]_ with the compensators of docs/model.md §8.9. The
    backlash inverse's internal model :math:`\hat w` is advanced with the
    *saturated* command, so it stays the identified model of what was applied.
    The adaptive inverse uses its current estimates and records its mode for
    :func:`adapt`.

    Parameters
    ----------
    u_d : float
        Desired actuator output :math:`u_{j,d} = \hat q_j u_{j,\varrho}`.
    u_max : float
        Saturation level.
    par : ndarray
        Flat row holding the block from :func:`inverse_params` at ``p0``.
    p0 : int
        Offset of the parameter block.
    state : ndarray
        Flat row holding the compensator state (INV_STATE_SIZE) at ``s0``,
        updated in place.
    s0 : int
        Offset of the state block.

    Returns
    -------
    float
        Saturated motor command u.
    """
    kind = int(par[p0 + INV_KIND])
    u_prev = state[s0 + IS_UPREV]
    w_hat = state[s0 + IS_WHAT]
    m, b_r, b_l = par[p0 + INV_M], par[p0 + INV_BR], par[p0 + INV_BL]
    mode = MODE_HOLD
    if kind == KIND_ADAPTIVE:  # the internal model uses the estimates
        m = state[s0 + IS_THETA]
        b_r = state[s0 + IS_THETA + 1] / m
        b_l = state[s0 + IS_THETA + 2] / m
        u, mode = adaptive_inverse_command(
            u_d,
            w_hat,
            u_prev,
            m,
            state[s0 + IS_THETA + 1],
            state[s0 + IS_THETA + 2],
            par[p0 + INV_EPS],
        )
    elif kind == KIND_BACKLASH:
        u = backlash_inverse_command(u_d, w_hat, u_prev, m, b_r, b_l, par[p0 + INV_EPS])
    elif kind == KIND_PI:  # pi_inverse_step on the packed rows
        n_ops = int(par[p0 + INV_NOPS])
        u = par[p0 + INV_C] + par[p0 + INV_P0] * u_d
        for i in range(n_ops):
            z = model_play_step(state[s0 + IS_Z + i], u_d, par[p0 + INV_R + i])
            state[s0 + IS_Z + i] = z
            u += par[p0 + INV_P + i] * z
    elif kind == KIND_HYSTERESIS:
        u = hysteresis_inverse(u_d, par[p0 + INV_C])
    else:
        u = u_d
    u_sat = min(max(u, -u_max), u_max)  # saturation after the inverse (§8.13)
    if kind in (KIND_BACKLASH, KIND_ADAPTIVE):
        state[s0 + IS_WHAT] = model_backlash_step(w_hat, u_sat, m, b_r, b_l)
    if u_sat != u:  # a saturated step does not adapt
        mode = MODE_HOLD
    state[s0 + IS_MODE] = mode
    state[s0 + IS_UPREV] = u_sat
    return u_sat


@njit(cache=True)
def adapt(
    eta_n: float,
    dt: float,
    par: FloatArray,
    p0: int,
    state: FloatArray,
    s0: int,
) -> None:
    r"""Parameter update of the adaptive inverse after a tick (no-op otherwise).

    The projected update law of :mod:`controllers.adaptive_inverse` with this
    tick's mode and command (both recorded by :func:`compensate`) and the
    controller's last compensated error :math:`\eta_{j,n}`:
    :math:`\hat\theta \leftarrow \operatorname{clip}_\Theta(\hat\theta + dt\,
    \Gamma(\omega\eta_{j,n} - \sigma_\theta(\hat\theta - \theta_0)))`.
    """
    if int(par[p0 + INV_KIND]) != KIND_ADAPTIVE:
        return
    ai, th = p0 + INV_AI, s0 + IS_THETA
    omega = adaptive_regressor(state[s0 + IS_MODE], state[s0 + IS_UPREV])
    rates = (par[ai + AI_RATE_M], par[ai + AI_RATE_GAP], par[ai + AI_RATE_GAP])
    for r in range(3):
        state[th + r] = projected_step(
            state[th + r],
            rates[r],
            omega[r] * eta_n,
            par[ai + AI_LEAK],
            par[ai + AI_THETA0 + r],
            par[ai + AI_LO + r],
            par[ai + AI_HI + r],
            dt,
        )
