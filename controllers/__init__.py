"""Scripted controllers and actuator compensators (numpy + numba only).

``make(name, ctx, **options)`` builds a registered controller from a
:class:`ControlContext` (never from the true plant); ``options`` override fields of
the controller's parameter dataclass (unknown names raise ``TypeError``).

============================  ================================================
name                          controller (docs/model.md section)
============================  ================================================
``atcbaic``                   the paper's scheme, §8
``atcbaic-nocomp``            (a) identity inverse, u = sat(u_d), §9.1
``lk``                        (b) LK-style: current-state regressors + capped
                              kappa damping, §9.2
``dsc``                       (c) dynamic surface control: q = 0, eta = nu, §9.3
``pid``                       (d) linear consensus PID with the approximate
                              inverse, §9.4
``atcbaic-adaptive-inverse``  the paper's scheme with the adaptive backlash
                              inverse (Tao-Kokotovic, online estimates)
                              instead of the fixed identified one, §8.9.5
                              (:mod:`controllers.adaptive_inverse`)
``atcbaic-tuned``             ATCBAIC whose design constants the bench takes
                              from a tuning run (``masenv tune atcbaic``);
                              specification constants when built bare
``atcbaic-ars-inverse``       ATCBAIC whose fixed backlash inverse (per agent
                              slope and crossings) the bench takes from an
                              identification run (``masenv tune inverse``);
                              the designer's inverse when built bare
``pid-ff``                    consensus PID plus feed-forward of the received
                              consensus velocity and its rate
                              (:mod:`controllers.pid_ff`)
============================  ================================================
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from controllers.atcbaic import Atcbaic, AtcbaicParams
from controllers.base import ControlContext, Controller
from controllers.pid import Pid, PidParams
from controllers.pid_ff import PidFf, PidFfParams

__all__ = ["Atcbaic", "AtcbaicParams", "ControlContext", "Controller", "Pid"]
__all__ += ["PidFf", "PidFfParams", "PidParams", "defaults", "make", "names"]

_Factory = Callable[[ControlContext, Any, str], Controller]

#: name -> (controller class, default parameters)
_REGISTRY: dict[str, tuple[_Factory, Any]] = {
    "atcbaic": (Atcbaic, AtcbaicParams()),
    "atcbaic-nocomp": (Atcbaic, AtcbaicParams(backlash_compensation=False)),
    "lk": (Atcbaic, AtcbaicParams(regressor_lags=(), lk_damping=True)),
    "dsc": (Atcbaic, AtcbaicParams(compensation=False)),
    "pid": (Pid, PidParams()),
    "atcbaic-adaptive-inverse": (Atcbaic, AtcbaicParams(adaptive_inverse=True)),
    "atcbaic-tuned": (Atcbaic, AtcbaicParams()),
    "pid-ff": (PidFf, PidFfParams()),
    "atcbaic-ars-inverse": (Atcbaic, AtcbaicParams()),
}


def names() -> list[str]:
    """Names of the registered controllers."""
    return list(_REGISTRY)


def defaults(name: str) -> Any:
    """Default parameter dataclass of controller ``name``."""
    return _lookup(name)[1]


def make(name: str, ctx: ControlContext, **options: Any) -> Controller:
    """Build controller ``name`` for ``ctx``; ``options`` override its parameters.

    Examples
    --------
    >>> from dataclasses import replace
    >>> from masenv.scenarios import get
    >>> scn = get("default")
    >>> scn = scn.replace(sim=replace(scn.sim, substeps=1))
    >>> ctx = ControlContext.from_scenario(scn)
    >>> make("atcbaic", ctx, regressor_lags=(0.1, 0.2)).name
    'atcbaic'
    """
    factory, base = _lookup(name)
    params = dataclasses.replace(base, **options) if options else base
    return factory(ctx, params, name)


def _lookup(name: str) -> tuple[_Factory, Any]:
    try:
        return _REGISTRY[name]
    except KeyError:
        known = ", ".join(_REGISTRY)
        raise ValueError(f"unknown controller {name!r}; known: {known}") from None
