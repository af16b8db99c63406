r"""Backlash-dominant scenarios: where the actuator, not the consensus chain, decides.

On the paper scenario the backlash gaps (0.1-0.5 command units) are small against
the commands the task needs, and the error decomposition
(:mod:`train.bench.decompose`) attributes about 10 % of ATCBAIC-nocomp's RMS to them and
more than half to the consensus-chain estimation error. A learned compensator
cannot show that it learned backlash there. This family widens the gaps relative
to the commands (the paper's own reasoning: motor backlash grows with wear,
Li et al. [1]_ section 1 and future work; Tao and Kokotovic [2]_ model a worn gear
train by exactly these parameters) until backlash is the dominant cause (share
>= 50 %, checked by ``tests/physics/test_backlash_family.py``):

=========================  ====================================================
name                       what the plant has / what the designer knows
=========================  ====================================================
``backlash-wide-drift``    gaps :data:`WIDE_GAP_FACTOR` x the paper's, breathing
                           +-:data:`WIDE_DRIFT` once per episode; the designer's
                           identification predates the wear (the paper
                           scenario's identified actuator): stale parameters
``backlash-asym``          one-sided wear: right crossings
                           :data:`ASYM_RIGHT` x, left :data:`ASYM_LEFT` x the
                           wide gaps; the designer identified a *symmetric*
                           backlash of the same mean width
``backlash-unknown``       the wide gaps (no drift); the designer knows only
                           that there is backlash: nominal actuator = a
                           zero-width backlash of unit slope (its inverse adds
                           no gap offset: ``atcbaic`` is within 1 % of
                           ``atcbaic-nocomp`` there)
``backlash-pi-mismatch``   structural mismatch: true Prandtl-Ishlinskii
                           actuators (docs/model.md §3.2) with thresholds
                           :data:`PI_THRESHOLD_FACTOR` x the defaults; the
                           designer assumes plain backlash with the PI's
                           weighted mean threshold as gap (:func:`pi_equivalent`)
=========================  ====================================================

Everything else (agents, delays, graph, leader, disturbances) is the paper
scenario's, so rows of different scenarios differ by the actuator alone.
:func:`wide_drift` takes the gap factor as an argument: the gap sweep of
``python -m train.gap_sweep`` builds the same scenario at 0.5x-3x its factor.

References
----------
.. [1] H. Li, X. Y. Zhang, Z. Li et al., "Adaptive consensus control of heterogeneous
   multi-agent time-delay systems with motor backlash compensator and its
   application", Sci. China Inf. Sci. 69(4):149202, 2026.
.. [2] G. Tao and P. V. Kokotovic, "Adaptive control of plants with unknown
   backlash", IEEE Trans. Autom. Control 40(2):326-330, 1995.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from masenv.scenarios.paper import NOMINAL_GAIN_FACTOR, default
from masenv.simulator.config import ActuatorConfig, NominalAgent, Scenario

__all__ = [
    "ASYM_LEFT",
    "ASYM_RIGHT",
    "PI_THRESHOLD_FACTOR",
    "WIDE_DRIFT",
    "WIDE_DRIFT_FREQ",
    "WIDE_GAP_FACTOR",
    "asym",
    "pi_equivalent",
    "pi_mismatch",
    "unknown",
    "wide_drift",
]

#: True gaps relative to the paper scenario's (set by the decomposition: the
#: factor whose backlash share of ATCBAIC-nocomp's RMS is >= 50 %).
WIDE_GAP_FACTOR = 12.0
#: Relative amplitude of the gaps' slow drift (wear and temperature).
WIDE_DRIFT = 0.3
#: Drift frequency (rad/s): one cycle per 40 s episode.
WIDE_DRIFT_FREQ = 2 * np.pi / 40.0
#: One-sided wear: right / left crossings relative to the wide gaps.
ASYM_RIGHT = 1.6
ASYM_LEFT = 0.4
#: PI thresholds relative to the docs/model.md §3.2 defaults.
PI_THRESHOLD_FACTOR = 12.0


def _widened(act: ActuatorConfig, factor: float, drift: float) -> ActuatorConfig:
    return dataclasses.replace(
        act.scaled(gap_factor=factor),
        gap_drift=drift,
        gap_drift_freq=WIDE_DRIFT_FREQ if drift > 0 else 0.0,
    )


def wide_drift(
    gap_factor: float = WIDE_GAP_FACTOR,
    drift: float = WIDE_DRIFT,
    name: str = "backlash-wide-drift",
) -> Scenario:
    """Worn gears: gaps ``gap_factor`` x the paper's, drifting by ``drift``.

    The designer's knowledge is the paper scenario's (identified before the wear:
    gaps 0.85 x the *original* ones, slope 15 % low, gain 20 % high).
    """
    scn = default()
    agents = tuple(
        dataclasses.replace(a, actuator=_widened(a.actuator, gap_factor, drift))
        for a in scn.agents
    )
    return scn.replace(name=name, agents=agents)


def asym() -> Scenario:
    """One-sided wear; the designer's backlash is symmetric with the mean width.

    The designer measured the total width and the slope correctly but assumed the
    gap centred on zero: the inverse misses the centre offset
    ``(B_r + B_l) / 2`` (0.6 x the wide half-width) at every reversal.
    """
    scn = default()
    agents = []
    nominal = []
    for a, nom in zip(scn.agents, scn.nominal, strict=True):
        wide = a.actuator.scaled(gap_factor=WIDE_GAP_FACTOR)
        true = dataclasses.replace(
            wide,
            gap_right=wide.gap_right * ASYM_RIGHT,
            gap_left=wide.gap_left * ASYM_LEFT,
        )
        half = 0.5 * (true.gap_right - true.gap_left)  # the measured total width
        ident = dataclasses.replace(
            true, gap_right=half, gap_left=-half, gap_drift=0.0, gap_drift_freq=0.0
        )
        agents.append(dataclasses.replace(a, actuator=true))
        nominal.append(dataclasses.replace(nom, actuator=ident))
    return scn.replace(
        name="backlash-asym", agents=tuple(agents), nominal=tuple(nominal)
    )


def unknown() -> Scenario:
    """Wide static gaps; the designer knows only that there is backlash.

    Nominal actuator: ``backlash`` of unit slope and zero width (no parameter
    identified; its inverse adds no gap offset), channel gain ``1.2 b`` (the
    paper's 20 % over-estimate of the gain, without the unknown slope). A residual
    deriving its authority from the identified gaps (``beta=None``) gets only
    ``beta_floor`` here: give it an explicit ``beta``.
    """
    scn = wide_drift(drift=0.0, name="backlash-unknown")
    nominal = tuple(
        NominalAgent(
            kind=a.kind,
            order=a.order,
            gain=NOMINAL_GAIN_FACTOR * a.gain,
            actuator=ActuatorConfig(
                kind="backlash", slope=1.0, gap_right=0.0, gap_left=0.0
            ),
        )
        for a in scn.agents
    )
    return scn.replace(nominal=nominal)


def pi_equivalent(act: ActuatorConfig) -> ActuatorConfig:
    r"""Plain backlash a designer fits to a PI actuator.

    Slope :math:`m = p_0 + \sum_i p_i` (the PI's slope on a monotone branch) and
    half-width :math:`B = \sum_i p_i r_i / m` (the output lost at a full reversal
    divided by the slope, split evenly), centred on the PI centre.
    """
    m = act.pi_p0 + sum(act.pi_weights)
    gap = sum(p * r for p, r in zip(act.pi_weights, act.pi_thresholds, strict=True))
    gap /= m
    return ActuatorConfig(
        kind="backlash",
        slope=m,
        gap_right=act.pi_center + gap,
        gap_left=act.pi_center - gap,
    )


def pi_mismatch() -> Scenario:
    """True wide PI actuators; the controller assumes plain backlash."""
    scn = default()
    true = ActuatorConfig(kind="pi").scaled(gap_factor=PI_THRESHOLD_FACTOR)
    agents = tuple(dataclasses.replace(a, actuator=true) for a in scn.agents)
    nominal = tuple(
        dataclasses.replace(
            nom, gain=NOMINAL_GAIN_FACTOR * a.gain, actuator=pi_equivalent(true)
        )
        for a, nom in zip(agents, scn.nominal, strict=True)
    )
    return scn.replace(name="backlash-pi-mismatch", agents=agents, nominal=nominal)
