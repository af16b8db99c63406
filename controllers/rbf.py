r"""Gaussian radial-basis regressors of the ATCBAIC networks (method-spec 4.4).

Two node arrangements, both :math:`\psi_l(z) = \exp(-\|(z - c_l) \oslash b\|^2)`:

* **own networks** :math:`\psi_{j,i}` on
  :math:`\hat z_{j,i} = [\bar x_{j,i}(t), \bar x_{j,i}(t - \bar\tau)]`: centres on the
  diagonal, :math:`c_l = c_l \mathbb{1}` with :math:`c_l` evenly spaced in
  :math:`[-5, 5]`, one isotropic width (:func:`rbf_diagonal`); one bank of M nodes
  per design lag :math:`\bar\tau` (the finite-cover reading of method-spec 4.4);
* **neighbour network** :math:`\psi_{j,L}`: for each in-neighbour k a
  tensor grid on :math:`(y_k, (y_k - y_k(t - \bar\tau_L)) / \bar\tau_L)`, weighted by
  :math:`a_{jk}` (:func:`rbf_grid`).

References
----------
.. [1] R. M. Sanner and J.-J. E. Slotine, "Gaussian networks for direct adaptive
   control", IEEE Trans. Neural Netw. 3(6):837-863, 1992.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from masenv.types import FloatArray

__all__ = ["diagonal_centres", "rbf_diagonal", "rbf_grid"]


def diagonal_centres(nodes: int, span: float) -> FloatArray:
    """Scalar node positions evenly spaced in ``[-span, span]`` (M = ``nodes``).

    Examples
    --------
    >>> diagonal_centres(11, 5.0).tolist()[:3]
    [-5.0, -4.0, -3.0]
    """
    if nodes == 1:
        return np.zeros(1)
    return np.linspace(-span, span, nodes)


@njit(cache=True, inline="always")
def rbf_diagonal(
    psi: FloatArray,
    z_now: FloatArray,
    z_lag: FloatArray,
    dim: int,
    centres: FloatArray,
    inv_width2: float,
    with_lag: bool,
) -> None:
    r"""Diagonal-centre Gaussian regressor of one bank, written into ``psi``.

    .. math::

        \psi_l = \exp\Bigl(-\frac{\sum_{d < i}(z_d(t) - c_l)^2
                 + \sum_{d < i}(z_d(t - \bar\tau) - c_l)^2}{b^2}\Bigr),
        \qquad l = 1..M

    The lagged sum is omitted when ``with_lag`` is False (current-state regressor,
    the LK baseline of method-spec 5.1 b).

    Parameters
    ----------
    psi : ndarray, shape (M,)
        Output, overwritten.
    z_now, z_lag : ndarray, shape (>= dim,)
        Current and lagged inputs :math:`[y, \hat x_2, \dots]`.
    dim : int
        Number of leading inputs used (the step index i).
    centres : ndarray, shape (M,)
        Diagonal centre positions :math:`c_l`.
    inv_width2 : float
        :math:`1 / b^2`.
    with_lag : bool
        Whether the lagged inputs enter.
    """
    for node in range(centres.size):
        c = centres[node]
        r2 = 0.0
        for d in range(dim):
            e = z_now[d] - c
            r2 += e * e
        if with_lag:
            for d in range(dim):
                e = z_lag[d] - c
                r2 += e * e
        psi[node] = math.exp(-r2 * inv_width2)


@njit(cache=True, inline="always")
def rbf_grid(
    psi: FloatArray,
    weight: float,
    y: float,
    v: float,
    centres_y: FloatArray,
    centres_v: FloatArray,
    inv_width2_y: float,
    inv_width2_v: float,
) -> None:
    r"""Weighted tensor-grid Gaussian regressor of one neighbour, into ``psi``.

    .. math::

        \psi_{g G_v + h} = a_{jk}
            \exp\Bigl(-\frac{(y_k - c^y_g)^2}{b_y^2}\Bigr)
            \exp\Bigl(-\frac{(v_k - c^v_h)^2}{b_v^2}\Bigr)

    The Gaussian separates, so only :math:`G_y + G_v` exponentials are evaluated:
    the v-factors go to ``psi[:G_v]`` first and the rows are filled from the last
    to the first, so row 0 reads its factors before overwriting them.

    Parameters
    ----------
    psi : ndarray, shape (G_y * G_v,)
        Output, overwritten.
    weight : float
        Edge weight :math:`a_{jk}`.
    y, v : float
        Neighbour output and lagged-difference velocity.
    centres_y, centres_v : ndarray
        Grid lines :math:`c^y_g`, :math:`c^v_h`.
    inv_width2_y, inv_width2_v : float
        :math:`1 / b_y^2`, :math:`1 / b_v^2`.
    """
    gv = centres_v.size
    for h in range(gv):
        e = v - centres_v[h]
        psi[h] = math.exp(-e * e * inv_width2_v)
    for g in range(centres_y.size - 1, -1, -1):
        e = y - centres_y[g]
        fy = weight * math.exp(-e * e * inv_width2_y)
        for h in range(gv):
            psi[g * gv + h] = fy * psi[h]
