r"""Consensus velocity from received rates, shared by the learner view and controllers.

.. math::

    v^*_j = \frac{\sum_k a_{jk}\,\dot y_k + b_j\,\dot y_r}{\sum_k a_{jk} + b_j},

the weighted mean of the neighbours' output rates and the leader velocity that
agent j receives (0 for an agent with no in-edge and no pin). Callers pass the two
sums, so each may filter the received rates its own way.
"""

from __future__ import annotations

from numba import njit

__all__ = ["consensus_velocity"]


@njit(cache=True, inline="always")
def consensus_velocity(num: float, den: float) -> float:
    r""":math:`v^*_j` from :math:`num = \sum_k a_{jk}\dot y_k + b_j\dot y_r` and
    :math:`den = \sum_k a_{jk} + b_j` (0 if ``den <= 0``)."""
    return num / den if den > 0.0 else 0.0
