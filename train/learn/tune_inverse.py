r"""The per-agent backlash inverse identified by ``masenv tune inverse``.

Row ``atcbaic-ars-inverse`` is ATCBAIC whose fixed backlash inverse is built from a
per-agent backlash :math:`(m_j, B_{r,j}, B_{l,j})` instead of the designer's
identified actuator (``AtcbaicParams.inverse_*``). :class:`InverseSpace` maps the
search vector :math:`z \in R^{3N}` (agent j owns entries 3j, 3j + 1, 3j + 2) to
those parameters around the designer's identification :math:`(\hat m_j,
\hat B_{r,j}, \hat B_{l,j})`:

.. math::

    m_j = \hat m_j\, e^{z_{3j}}, \qquad
    B_{r,j} = \max(0,\ \hat B_{r,j} + g\, z_{3j+1}), \qquad
    B_{l,j} = \min(0,\ \hat B_{l,j} - g\, z_{3j+2}),

with :math:`g` = :data:`GAP_UNIT` command units and every entry clipped to its
bounds first, so :math:`z = 0` is the designer's inverse (``atcbaic``) and a
positive crossing entry widens that side of the gap. A crossing entry's lower
bound is where that crossing reaches 0, so no entry has a flat stretch a search
could drift into and not return from. The crossings move
linearly because the designer's gap may be zero (``backlash-unknown``). An agent
whose identified actuator is not a backlash starts from unit slope and zero
width. The parameters are constants per agent, identified from closed-loop
episodes by the ARS search of :mod:`train.learn.tune`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from masenv.simulator.config import NominalAgent

__all__ = ["GAP_BOUND", "GAP_UNIT", "INVERSE_FIELDS", "SLOPE_BOUND", "InverseSpace"]

#: Command units of one unit of a crossing entry of z.
GAP_UNIT = 1.0
#: Most a crossing may move from the designer's, in units of GAP_UNIT either way.
GAP_BOUND = 20.0
#: Most the slope may change from the designer's, as a log factor either way (a
#: lower slope also raises the loop gain, which the search would otherwise use
#: in place of the gaps).
SLOPE_BOUND = math.log(1.25)
#: ATCBAIC option fields set per agent, in the order of z's entries per agent.
INVERSE_FIELDS: tuple[str, str, str] = (
    "inverse_slope",
    "inverse_gap_right",
    "inverse_gap_left",
)


@dataclass(frozen=True, slots=True)
class InverseSpace:
    """Per-agent inverse backlash around the designer's identification.

    Parameters
    ----------
    slope, gap_right, gap_left : ndarray, shape (N,)
        The designer's identified slope and crossings per agent (z = 0).
    controller : str
        Registry name the options are for.
    """

    slope: np.ndarray
    gap_right: np.ndarray
    gap_left: np.ndarray
    controller: str = "atcbaic-ars-inverse"

    @classmethod
    def from_nominal(cls, nominal: Sequence[NominalAgent]) -> InverseSpace:
        """The space around the designer's actuators ``nominal`` (one per agent)."""
        rows = []
        for nom in nominal:
            act = nom.actuator
            if act.kind == "backlash":
                rows.append((act.slope, act.gap_right, act.gap_left))
            else:
                rows.append((1.0, 0.0, 0.0))
        if not rows:
            raise ValueError("InverseSpace.from_nominal: no agent")
        m, r, lft = (np.array(c, dtype=np.float64) for c in zip(*rows, strict=True))
        return cls(slope=m, gap_right=r, gap_left=lft)

    @property
    def num_agents(self) -> int:
        """N."""
        return int(self.slope.size)

    @property
    def dim(self) -> int:
        """Number of searched entries, 3 N."""
        return 3 * self.num_agents

    @property
    def lower(self) -> np.ndarray:
        """Lower bounds of z (3 N,): the slope's, and each crossing at 0."""
        low = np.empty((self.num_agents, 3))
        low[:, 0] = -SLOPE_BOUND
        low[:, 1] = -self.gap_right / GAP_UNIT
        low[:, 2] = self.gap_left / GAP_UNIT
        return low.reshape(-1)

    @property
    def upper(self) -> np.ndarray:
        """Upper bounds of z (3 N,)."""
        return np.tile([SLOPE_BOUND, GAP_BOUND, GAP_BOUND], self.num_agents)

    @property
    def names(self) -> tuple[str, ...]:
        """``field[agent]`` (agent from 1) of every entry of z."""
        n = self.num_agents
        return tuple(f"{f}[{j + 1}]" for j in range(n) for f in INVERSE_FIELDS)

    def clip(self, z: np.ndarray) -> np.ndarray:
        """``z`` inside the bounds."""
        return np.clip(np.asarray(z, dtype=np.float64), self.lower, self.upper)

    def parameters(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Slope, right and left crossing per agent of ``z`` (each (N,))."""
        zz = self.clip(z).reshape(self.num_agents, 3)
        m = self.slope * np.exp(zz[:, 0])
        right = np.maximum(0.0, self.gap_right + GAP_UNIT * zz[:, 1])
        left = np.minimum(0.0, self.gap_left - GAP_UNIT * zz[:, 2])
        return m, right, left

    def values(self, z: np.ndarray) -> np.ndarray:
        """The parameters of ``z`` in the order of :attr:`names` (3 N,)."""
        return np.stack(self.parameters(z), axis=1).reshape(-1)

    def options(self, z: np.ndarray) -> dict[str, Any]:
        """Controller options (``controllers.make`` keywords) of ``z``."""
        return {
            f: tuple(float(v) for v in vals)
            for f, vals in zip(INVERSE_FIELDS, self.parameters(z), strict=True)
        }

    def table(self, z: np.ndarray) -> dict[str, float]:
        """``{name: value}`` of ``z`` (JSON data)."""
        return {n: float(v) for n, v in zip(self.names, self.values(z), strict=True)}
