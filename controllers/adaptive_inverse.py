r"""Adaptive backlash inverse with online parameter estimation (Tao-Kokotovic).

The classical alternative to a fixed inverse built from identified parameters
(:func:`controllers.inverse.backlash_inverse_step`): the inverse's parameters are
estimated online from the controller's own error signal, projected onto bounds a
designer knows. Written for the ATCBAIC backstepping loop, where the actuator
output w is *not* measured, so the update is driven by the last compensated error
:math:`\eta_{j,n}`, the way (T1.16) drives :math:`\hat q_j`.

Backlash (docs/model.md §3.1) with slope m and crossings :math:`B_r \ge 0 \ge B_l`
is linear in the parameter vector [1]_ [2]_

.. math::

    \theta = (m,\ m B_r,\ m B_l)^T: \qquad
    w = \theta_1 u - \theta_2 \ \text{(right line)}, \qquad
    w = \theta_1 u - \theta_3 \ \text{(left line)}.

**Inverse** (the discrete right-inverse of docs/model.md §8.9 with estimates
:math:`\hat\theta`): with the internal model output :math:`\hat w` and the
dead-band :math:`\varepsilon`,

.. math::

    u = \begin{cases}
        (u_d + \hat\theta_2)/\hat\theta_1, & \chi_r = 1:\ u_d > \hat w + \varepsilon,\\
        (u_d + \hat\theta_3)/\hat\theta_1, & \chi_l = 1:\ u_d < \hat w - \varepsilon,\\
        u_{k-1}, & \text{otherwise (hold)},
    \end{cases}

then :math:`\hat w \leftarrow \hat{\mathcal B}(\hat w, \operatorname{sat}(u))`
with :math:`\hat m = \hat\theta_1`, :math:`\hat B_r = \hat\theta_2/\hat\theta_1`,
:math:`\hat B_l = \hat\theta_3/\hat\theta_1`.

**Error model.** While the true backlash moves on the line the inverse assumes,
:math:`u_d = \hat\theta_1 u - \hat\theta_2` and :math:`w = \theta_1 u - \theta_2`
(right), so

.. math::

    w - u_d = -\tilde\theta^T\omega, \qquad \tilde\theta = \hat\theta - \theta,
    \qquad \omega = (u,\ -\chi_r,\ -\chi_l)^T,

plus a bounded term :math:`d` during gap crossings (Tao-Kokotovic's
:math:`d(t)`, zero once the backlash is on its line again).

**Update law** (derived here for this loop). In the backstepping design the
actuator enters the last error through :math:`b_j w` with :math:`b_j > 0`, so the
cross term :math:`\eta_n b_j (w - u_d) = -b_j \eta_n \tilde\theta^T\omega` appears
in :math:`\dot V`; adding :math:`\tfrac{b_j}{2}\tilde\theta^T\Gamma^{-1}\tilde\theta`
to V and choosing

.. math::

    \dot{\hat\theta} = \operatorname{Proj}_{\Theta}\bigl(\Gamma\,\omega\,\eta_{j,n}
        - \Gamma\sigma_\theta(\hat\theta - \theta_0)\bigr)

cancels it (:math:`b_j` is absorbed in :math:`\Gamma`, only its sign is used). The
projection onto the box :math:`\Theta` keeps :math:`\hat\theta_1 > 0` and the
gaps' signs, so the inverse is always defined, and bounds the estimates against
:math:`d` [2]_; the optional leakage :math:`\sigma_\theta` pulls towards the
identified :math:`\theta_0`. The estimates are frozen (:math:`\omega = 0`) while
the inverse holds (no line is assumed) and while the command saturates (then the
error is the saturation's, not the parameters'). One forward-Euler step per
controller tick, then the box projection (clipping), as for :math:`\hat q_j`.

Symbol table:

==============  ========================  =========  ============================
code            symbol                    shape      equation
==============  ========================  =========  ============================
``theta``       \hat\theta                (3,)       update law (module doc)
``theta0``      \theta_0                  (3,)       identified start, leakage
``lo``, ``hi``  \Theta (box)              (3,)       projection set
``mode``        \chi_r - \chi_l           scalar     +1 right, -1 left, 0 frozen
``u``           u                         scalar     command (saturated)
``w_hat``       \hat w                    scalar     internal backlash model
``eta_n``       \eta_{j,n}                scalar     (T1.4), last compensated error
``rate_m``      \Gamma_{11}               scalar     slope rate
``rate_gap``    \Gamma_{22} = \Gamma_{33}  scalar     gap rates
``leak``        \sigma_\theta             scalar     leakage
==============  ========================  =========  ============================

References
----------
.. [1] G. Tao and P. V. Kokotovic, "Adaptive control of systems with backlash",
   Automatica 29(2):323-335, 1993.
.. [2] G. Tao and P. V. Kokotovic, *Adaptive Control of Systems with Actuator and
   Sensor Nonlinearities*, Wiley, 1996 (chapter 5: adaptive backlash inverse).
.. [3] J. Zhou, C. Zhang and C. Wen, "Robust adaptive output control of uncertain
   nonlinear plants with unknown backlash nonlinearity", IEEE Trans. Autom.
   Control 52(3):503-509, 2007 (a later, smooth adaptive inverse).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from controllers.base import check_nonneg, check_positive
from masenv.simulator.actuators import backlash_step
from masenv.simulator.config import ActuatorConfig
from masenv.simulator.types import FloatArray

__all__ = [
    "AI_SIZE",
    "DEFAULT_DESIGN",
    "MODE_HOLD",
    "MODE_LEFT",
    "MODE_RIGHT",
    "AdaptiveInverseDesign",
    "adaptive_inverse_command",
    "adaptive_inverse_step",
    "adaptive_regressor",
    "check_bounds",
    "projected_step",
]

#: Inverse modes: on the right line (chi_r = 1), left line (chi_l = 1), frozen.
MODE_RIGHT, MODE_LEFT, MODE_HOLD = 1.0, -1.0, 0.0

# parameter sub-block of the adaptive inverse (offsets from its start)
AI_RATE_M = 0  # Gamma_11
AI_RATE_GAP = 1  # Gamma_22 = Gamma_33
AI_LEAK = 2  # sigma_theta
AI_THETA0 = 3  # theta_0 (3)
AI_LO = 6  # lower bounds of the box (3)
AI_HI = 9  # upper bounds of the box (3)
AI_SIZE = 12


def check_bounds(
    owner: str, name: str, value: object, zero_lower: bool
) -> tuple[float, float]:
    """Validate a ``(lower, upper)`` pair of factors around 1 (ValueError naming it).

    ``zero_lower`` allows a lower factor of 0 (a gap may vanish; a slope may not).
    """
    try:
        vals = tuple(float(v) for v in value)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name}: expected (lower, upper)") from None
    if len(vals) != 2:
        raise ValueError(f"{owner}.{name}: expected (lower, upper), got {vals}")
    lo, hi = vals
    if zero_lower:
        check_nonneg(owner, name, lo)
    else:
        check_positive(owner, name, lo)
    check_positive(owner, name, hi)
    if not lo <= 1.0 <= hi:
        raise ValueError(
            f"{owner}.{name}: need lower <= 1 <= upper so the identified value is "
            f"inside, got {vals}"
        )
    return lo, hi


@dataclass(frozen=True, slots=True, kw_only=True)
class AdaptiveInverseDesign:
    r"""Design constants of the adaptive backlash inverse (module doc).

    The projection box :math:`\Theta` is what a designer knows beyond the
    identified actuator: the slope lies in ``slope_bounds`` times the identified
    :math:`\hat m_0` and each gap in ``gap_bounds`` times its identified value, so

    .. math::

        \hat\theta_1 \in \hat m_0 [s_-, s_+], \quad
        \hat\theta_2 \in \theta_{0,2} [s_- g_-, s_+ g_+], \quad
        \hat\theta_3 \in \theta_{0,3} [s_+ g_+, s_- g_-]

    (:math:`\theta_{0,3} \le 0`), the smallest box holding every
    :math:`(m, m B_r, m B_l)` consistent with those bounds.

    Parameters
    ----------
    rate_slope : float
        :math:`\Gamma_{11}`, adaptation rate of :math:`\hat m` (>= 0).
    rate_gap : float
        :math:`\Gamma_{22} = \Gamma_{33}`, rate of :math:`\widehat{m B_r}`,
        :math:`\widehat{m B_l}` (>= 0).
    leak : float
        :math:`\sigma_\theta`, leakage towards the identified :math:`\theta_0`
        (>= 0; 0: projection alone bounds the estimates).
    slope_bounds : tuple of float
        :math:`(s_-, s_+)`, ``0 < s_- <= 1 <= s_+``.
    gap_bounds : tuple of float
        :math:`(g_-, g_+)`, ``0 <= g_- <= 1 <= g_+``.
    """

    rate_slope: float = 0.0
    rate_gap: float = 2.0
    leak: float = 0.0
    slope_bounds: tuple[float, float] = (0.5, 2.0)
    gap_bounds: tuple[float, float] = (0.25, 4.0)

    def __post_init__(self) -> None:
        o = "AdaptiveInverseDesign"
        for name in ("rate_slope", "rate_gap", "leak"):
            check_nonneg(o, name, getattr(self, name))
        for name in ("slope_bounds", "gap_bounds"):
            vals = check_bounds(o, name, getattr(self, name), name == "gap_bounds")
            object.__setattr__(self, name, vals)

    def pack(self, actuator: ActuatorConfig) -> FloatArray:
        """``AI_*`` parameter block for one identified backlash actuator."""
        if actuator.kind != "backlash":
            raise ValueError(
                f"AdaptiveInverseDesign.pack: needs an identified backlash, got "
                f"{actuator.kind!r}"
            )
        m0 = actuator.slope
        theta0 = np.array([m0, m0 * actuator.gap_right, m0 * actuator.gap_left])
        s_lo, s_hi = self.slope_bounds
        g_lo, g_hi = self.gap_bounds
        out = np.zeros(AI_SIZE)
        out[AI_RATE_M] = self.rate_slope
        out[AI_RATE_GAP] = self.rate_gap
        out[AI_LEAK] = self.leak
        out[AI_THETA0 : AI_THETA0 + 3] = theta0
        out[AI_LO : AI_LO + 3] = (
            m0 * s_lo,
            theta0[1] * s_lo * g_lo,
            theta0[2] * s_hi * g_hi,
        )
        out[AI_HI : AI_HI + 3] = (
            m0 * s_hi,
            theta0[1] * s_hi * g_hi,
            theta0[2] * s_lo * g_lo,
        )
        return out


#: The default design (its fields are the defaults of the ATCBAIC ``inv_*`` fields).
DEFAULT_DESIGN = AdaptiveInverseDesign()


@njit(cache=True, inline="always")
def adaptive_inverse_command(
    u_d: float,
    w_hat: float,
    u_prev: float,
    theta1: float,
    theta2: float,
    theta3: float,
    eps: float,
) -> tuple[float, float]:
    r"""Command and mode of the inverse with the estimates :math:`\hat\theta`.

    The three cases of the module docstring; returns the unsaturated command and
    :data:`MODE_RIGHT`, :data:`MODE_LEFT` or :data:`MODE_HOLD`.
    """
    if u_d > w_hat + eps:
        return (u_d + theta2) / theta1, MODE_RIGHT
    if u_d < w_hat - eps:
        return (u_d + theta3) / theta1, MODE_LEFT
    return u_prev, MODE_HOLD


@njit(cache=True)
def adaptive_inverse_step(
    u_d: float,
    w_hat: float,
    u_prev: float,
    theta1: float,
    theta2: float,
    theta3: float,
    eps: float,
    u_max: float,
) -> tuple[float, float, float]:
    r"""One step of the backlash inverse with the estimates :math:`\hat\theta`.

    Command (:func:`adaptive_inverse_command`), saturation, then the internal model
    :math:`\hat w \leftarrow \hat{\mathcal B}(\hat w, u)` with
    :math:`\hat m = \hat\theta_1`, :math:`\hat B_r = \hat\theta_2/\hat\theta_1`,
    :math:`\hat B_l = \hat\theta_3/\hat\theta_1`. A saturated step is frozen
    (mode hold): the error it leaves is the saturation's, not the parameters'.

    Parameters
    ----------
    u_d : float
        Desired actuator output.
    w_hat : float
        Internal model output :math:`\hat w_{k-1}`.
    u_prev : float
        Previous (saturated) command, held inside the dead-band.
    theta1, theta2, theta3 : float
        Estimates :math:`\hat\theta = (\hat m, \widehat{m B_r}, \widehat{m B_l})`,
        ``theta1 > 0``.
    eps : float
        Direction dead-band :math:`\varepsilon`.
    u_max : float
        Saturation level.

    Returns
    -------
    u : float
        Saturated motor command.
    w_hat : float
        Updated internal model output.
    mode : float
        :data:`MODE_RIGHT`, :data:`MODE_LEFT` or :data:`MODE_HOLD`.
    """
    u, mode = adaptive_inverse_command(u_d, w_hat, u_prev, theta1, theta2, theta3, eps)
    u_sat = min(max(u, -u_max), u_max)
    if u_sat != u:
        mode = MODE_HOLD
    w_new = backlash_step(w_hat, u_sat, theta1, theta2 / theta1, theta3 / theta1)
    return u_sat, w_new, mode


@njit(cache=True, inline="always")
def adaptive_regressor(mode: float, u: float) -> tuple[float, float, float]:
    r"""Regressor :math:`\omega = (u, -\chi_r, -\chi_l)` of this tick's mode.

    Zero while the inverse holds or saturates (:data:`MODE_HOLD`): no line is
    assumed, so the error model does not apply and the estimates are frozen.
    """
    if mode == MODE_RIGHT:
        return u, -1.0, 0.0
    if mode == MODE_LEFT:
        return u, 0.0, -1.0
    return 0.0, 0.0, 0.0


@njit(cache=True, inline="always")
def projected_step(
    th: float,
    rate: float,
    omega_eta: float,
    leak: float,
    th0: float,
    lo: float,
    hi: float,
    dt: float,
) -> float:
    r"""One forward-Euler step of one estimate, then its box projection.

    .. math::

        \hat\theta_r \leftarrow \operatorname{clip}_{[lo_r, hi_r]}\Bigl(
            \hat\theta_r + dt\,\Gamma_{rr}\bigl(\omega_r\,\eta_{j,n}
            - \sigma_\theta(\hat\theta_r - \theta_{0,r})\bigr)\Bigr)

    (``omega_eta`` is :math:`\omega_r \eta_{j,n}`); the update law of the module
    docstring, one component at a time.
    """
    th += dt * rate * (omega_eta - leak * (th - th0))
    return min(max(th, lo), hi)
