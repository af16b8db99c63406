r"""Actuator compensation shared by every controller: inverse, then saturation.

The second half of (T1.13) in [1]_ (method-spec 3.3-3.4):

.. math::

    u_j = \operatorname{sat}_{u_{max}}\bigl(\hat{\mathcal{B}}_j^{-1}[u_{j,d}]\bigr),

where :math:`\hat{\mathcal{B}}_j^{-1}` is built from the *identified* actuator of
:class:`masenv.config.NominalAgent` (never the true one): the discrete backlash
right-inverse with an internal model for ``backlash``, the analytic
Prandtl-Ishlinskii inverse for ``pi``, the linear-part inverse for ``hysteresis``
and the identity for ``none`` (or when compensation is switched off, baseline (a)
of method-spec 5.1). The inverses themselves live in :mod:`controllers.inverse`.

Per-agent parameters and state are packed float64 blocks with the fixed offsets
``INV_*`` (parameters) and ``IS_*`` (state) below, so a controller kernel carries one
parameter block and one state block per agent.

References
----------
.. [1] H. Li, X. Y. Zhang, Z. Li et al., "Adaptive consensus control of heterogeneous
   multi-agent time-delay systems with motor backlash compensator and its
   application", Sci. China Inf. Sci. 69(4):149202, 2026.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from controllers.inverse import (
    backlash_inverse_step,
    hysteresis_inverse,
    pi_inverse_params,
    pi_inverse_step,
)
from masenv.actuators import backlash_step
from masenv.config import MAX_PI_OPERATORS, ActuatorConfig
from masenv.types import FloatArray

__all__ = [
    "INV_PARAM_SIZE",
    "INV_STATE_SIZE",
    "KIND_BACKLASH",
    "KIND_HYSTERESIS",
    "KIND_NONE",
    "KIND_PI",
    "compensate",
    "inverse_params",
    "inverse_reset",
]

#: Compensator kinds (same order as :data:`masenv.config.ACTUATOR_KINDS`).
KIND_NONE, KIND_BACKLASH, KIND_PI, KIND_HYSTERESIS = 0, 1, 2, 3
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
INV_PARAM_SIZE = INV_R + MAX_PI_OPERATORS

# state block
IS_UPREV = 0  # previous (saturated) command u(k-1)
IS_WHAT = 1  # internal backlash model output w_hat(k-1)
IS_Z = 2  # PI inverse play states (MAX_PI_OPERATORS)
INV_STATE_SIZE = IS_Z + MAX_PI_OPERATORS


def inverse_params(
    actuator: ActuatorConfig,
    *,
    enabled: bool,
    eps_inv: float,
    eps_p_factor: float,
) -> FloatArray:
    """Pack the compensator of one identified actuator into a parameter block.

    Parameters
    ----------
    actuator : ActuatorConfig
        *Identified* actuator of :class:`masenv.config.NominalAgent`.
    enabled : bool
        False gives the identity inverse :math:`u = \\operatorname{sat}(u_d)`.
    eps_inv : float
        Direction dead-band of the backlash inverse (method-spec 3.3 item 1).
    eps_p_factor : float
        PI regularisation :math:`\\varepsilon_p / \\hat m` for :math:`p_0 = 0`.

    Returns
    -------
    ndarray, shape (INV_PARAM_SIZE,)
        The packed parameter block.
    """
    out = np.zeros(INV_PARAM_SIZE)
    kind = _KINDS[actuator.kind] if enabled else KIND_NONE
    out[INV_KIND] = kind
    out[INV_EPS] = eps_inv
    if kind == KIND_BACKLASH:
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
    """Initial compensator state: u(-1) = 0, w_hat(-1) = w_hat(0), plays at zero."""
    state[:] = 0.0
    state[IS_WHAT] = par[INV_W0]


@njit(cache=True, inline="always")
def compensate(u_d: float, u_max: float, par: FloatArray, state: FloatArray) -> float:
    r"""Motor command from the desired actuator output, second half of (T1.13).

    .. math::

        u = \operatorname{sat}_{u_{max}}\bigl(\hat{\mathcal{B}}^{-1}[u_d]\bigr)

    Implements Eq. (T1.13) of [1]_ with the compensators of method-spec 3.3. The
    backlash inverse's internal model :math:`\hat w` is advanced with the
    *saturated* command, so it stays the identified model of what was applied.

    Parameters
    ----------
    u_d : float
        Desired actuator output :math:`u_{j,d} = \hat q_j u_{j,\varrho}`.
    u_max : float
        Saturation level.
    par : ndarray, shape (INV_PARAM_SIZE,)
        Block from :func:`inverse_params`.
    state : ndarray, shape (INV_STATE_SIZE,)
        Compensator state, updated in place.

    Returns
    -------
    float
        Saturated motor command u.
    """
    kind = int(par[INV_KIND])
    if kind == KIND_BACKLASH:
        u, _ = backlash_inverse_step(
            u_d,
            state[IS_WHAT],
            state[IS_UPREV],
            par[INV_M],
            par[INV_BR],
            par[INV_BL],
            par[INV_EPS],
        )
    elif kind == KIND_PI:
        n_ops = int(par[INV_NOPS])
        u = pi_inverse_step(
            state[IS_Z : IS_Z + n_ops],
            u_d,
            par[INV_P0],
            par[INV_P : INV_P + n_ops],
            par[INV_R : INV_R + n_ops],
            par[INV_C],
            n_ops,
        )
    elif kind == KIND_HYSTERESIS:
        u = hysteresis_inverse(u_d, par[INV_C])
    else:
        u = u_d
    u = min(max(u, -u_max), u_max)  # saturation after the inverse (method-spec 4.5)
    if kind == KIND_BACKLASH:
        state[IS_WHAT] = backlash_step(
            state[IS_WHAT], u, par[INV_M], par[INV_BR], par[INV_BL]
        )
    state[IS_UPREV] = u
    return u
