"""A controller is built from a ControlContext only; the context holds no plant."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest
from ctrl_helpers import design_rate

import controllers
from controllers import ControlContext
from masenv.simulator.config import AgentConfig, Scenario, Sinusoid

#: Packages whose objects the walk descends into (compiled kernels are skipped).
OWN_PACKAGES = {"controllers", "masenv"}


def _reachable(obj: Any, seen: set[int] | None = None) -> list[Any]:
    """Every object reachable from ``obj`` through attributes and containers."""
    seen = set() if seen is None else seen
    if id(obj) in seen or isinstance(obj, (str, bytes, int, float, bool, type(None))):
        return []
    seen.add(id(obj))
    out = [obj]
    if isinstance(obj, np.ndarray):
        return out
    if isinstance(obj, dict):
        children: list[Any] = [*obj.keys(), *obj.values()]
    elif isinstance(obj, (list, tuple, set, frozenset)):
        children = list(obj)
    elif dataclasses.is_dataclass(obj):
        children = [getattr(obj, f.name) for f in dataclasses.fields(obj)]
    elif type(obj).__module__.split(".")[0] in OWN_PACKAGES and hasattr(
        obj, "__dict__"
    ):
        children = list(vars(obj).values())  # our own objects (not numba's)
    else:
        children = []
    for child in children:
        out += _reachable(child, seen)
    return out


def _perturb_plant(scn: Scenario) -> Scenario:
    """Change true plant parameters (gain, delays, backlash, disturbance, x0) only."""
    agents = tuple(
        dataclasses.replace(
            a,
            gain=a.gain * 1.7,
            delays=tuple(d * 0.5 for d in a.delays),
            actuator=a.actuator.scaled(gap_factor=2.0, slope_factor=0.8),
            disturbances=(Sinusoid(state=1, amplitude=0.3, freq=2.0),),
            x0=tuple(0.1 + v for v in a.x0),
        )
        for a in scn.agents
    )
    return scn.replace(agents=agents)  # nominal untouched


def test_context_fields_are_the_designer_view() -> None:
    names = {f.name for f in dataclasses.fields(ControlContext)}
    assert names == {"nominal", "layout", "dt", "u_max", "message_dim", "message_scale"}


@pytest.mark.parametrize("name", ["default", "pi-actuator", "comm-delay"])
def test_context_contains_no_plant(name: str) -> None:
    ctx = ControlContext.from_scenario(design_rate(name))
    bad = [o for o in _reachable(ctx) if isinstance(o, (AgentConfig, Scenario))]
    assert bad == []


def test_changing_the_true_plant_leaves_the_context_unchanged() -> None:
    scn = design_rate("default")
    other = _perturb_plant(scn)
    assert other.agents != scn.agents
    assert ControlContext.from_scenario(other) == ControlContext.from_scenario(scn)


def test_changing_nominal_changes_the_context() -> None:
    scn = design_rate("default")
    nominal = (dataclasses.replace(scn.nominal[0], gain=2.0), *scn.nominal[1:])
    other = scn.replace(nominal=nominal)
    assert ControlContext.from_scenario(other) != ControlContext.from_scenario(scn)


@pytest.mark.parametrize("name", controllers.names())
def test_controllers_hold_no_plant(name: str) -> None:
    ctx = ControlContext.from_scenario(design_rate("default"))
    ctrl = controllers.make(name, ctx)
    ctrl.reset(2)
    bad = [o for o in _reachable(ctrl) if isinstance(o, (AgentConfig, Scenario))]
    assert bad == []
    assert isinstance(ctrl, controllers.Controller)


@pytest.mark.parametrize("name", controllers.names())
def test_true_plant_does_not_change_the_controller(name: str) -> None:
    """Same context => bit-identical parameters, so the plant cannot leak in."""
    scn = design_rate("default")
    a = controllers.make(name, ControlContext.from_scenario(scn))
    b = controllers.make(name, ControlContext.from_scenario(_perturb_plant(scn)))
    np.testing.assert_array_equal(a.par, b.par)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(a.cfg, b.cfg)  # type: ignore[attr-defined]


def test_registry() -> None:
    assert controllers.names() == [
        "atcbaic",
        "atcbaic-nocomp",
        "lk",
        "dsc",
        "pid",
        "atcbaic-adaptive-inverse",
        "atcbaic-tuned",
        "pid-ff",
        "atcbaic-ars-inverse",
    ]
    ctx = ControlContext.from_scenario(design_rate("default"))
    with pytest.raises(ValueError, match="unknown controller"):
        controllers.make("nope", ctx)
    with pytest.raises(TypeError):
        controllers.make("atcbaic", ctx, no_such_gain=1.0)
    ctrl = controllers.make("lk", ctx, lk_kappa_max=5.0)
    assert ctrl.params.lk_kappa_max == 5.0  # type: ignore[attr-defined]
    assert ctrl.params.regressor_lags == ()  # type: ignore[attr-defined]
    assert controllers.defaults("dsc").compensation is False


def test_atcbaic_refuses_a_slow_controller_period() -> None:
    scn = design_rate("default")
    slow = scn.replace(sim=dataclasses.replace(scn.sim, substeps=10))
    with pytest.raises(ValueError, match="substeps"):
        controllers.make("atcbaic", ControlContext.from_scenario(slow))
    controllers.make("pid", ControlContext.from_scenario(slow))  # PID is fine at 20 ms


def test_broadcast_needs_a_message_channel() -> None:
    ctx = ControlContext.from_scenario(design_rate("default"))
    with pytest.raises(ValueError, match="message_dim"):
        controllers.make("atcbaic", ctx, neighbour="broadcast")
    ctx2 = ControlContext.from_scenario(design_rate("default", message_dim=2))
    controllers.make("atcbaic", ctx2, neighbour="broadcast")


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("c", 0.0),
        ("iota", -1.0),
        ("lr", -1.0),
        ("rbf_nodes", 0),
        ("neighbour", "psychic"),
        ("observer_init", "random"),
        ("regressor_lags", (-0.1,)),
        ("q_hat_lower", 2.0),
        ("lk_tau_dot_max", 1.0),
    ],
)
def test_params_validation_names_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        controllers.AtcbaicParams(**{field: value})  # type: ignore[arg-type]


def test_lag_must_be_a_whole_number_of_periods() -> None:
    ctx = ControlContext.from_scenario(design_rate("default"))
    with pytest.raises(ValueError, match="regressor_lags"):
        controllers.make("atcbaic", ctx, regressor_lags=(0.2003,))


def test_pid_params_validation() -> None:
    with pytest.raises(ValueError, match="kp"):
        controllers.PidParams(kp=(1.0, 2.0))
    with pytest.raises(ValueError, match="t_f"):
        controllers.PidParams(t_f=0.0)


@pytest.mark.parametrize("name", ["atcbaic", "pid"])
def test_act_checks_shapes_and_fills_out(name: str) -> None:
    ctx = ControlContext.from_scenario(design_rate("default"))
    ctrl = controllers.make(name, ctx)
    obs = np.zeros((2, 5, ctx.layout.size), dtype=np.float32)
    with pytest.raises(ValueError, match="reset"):
        ctrl.act(obs)  # no reset yet
    ctrl.reset(2)
    with pytest.raises(ValueError, match="shape"):
        ctrl.act(obs[:1])
    out = np.full((2, 5, 1), np.nan)
    got = ctrl.act(obs, out=out)  # type: ignore[call-arg]
    assert got is out
    assert np.isfinite(out).all()
