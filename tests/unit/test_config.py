"""Config validation, overrides, JSON round trip and the scenario registry."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from masenv import scenarios
from masenv.compile import compile_scenario
from masenv.config import (
    ActuatorConfig,
    AgentConfig,
    CommConfig,
    GraphConfig,
    LeaderConfig,
    NoiseBand,
    SimConfig,
    Sinusoid,
    Term,
    apply_overrides,
    scenario_from_json,
    scenario_to_json,
)
from masenv.obs import ObsLayout


@pytest.mark.parametrize("name", scenarios.names())
def test_every_scenario_builds_and_round_trips(name: str) -> None:
    scn = scenarios.get(name)
    again = scenario_from_json(scenario_to_json(scn))
    assert again == scn
    assert scenario_to_json(again) == scenario_to_json(scn)
    p = compile_scenario(scn)
    assert p.n_agents == scn.size
    assert ObsLayout.for_scenario(scn).size == len(ObsLayout.for_scenario(scn).names())


def test_default_matches_method_spec_table() -> None:
    scn = scenarios.get("default")
    assert [a.order for a in scn.agents] == [2, 2, 3, 3, 3]
    assert [a.gain for a in scn.agents] == pytest.approx([1.2, 0.9, 4.0, 1 / 0.15, 5.0])
    assert scn.agents[2].delays == (0.2, 0.3, 0.15)
    assert scn.agents[1].actuator.gap_right == 0.40
    assert scn.agents[1].actuator.gap_left == -0.35
    h = np.asarray(scn.graph.adjacency).sum(axis=1) + np.asarray(scn.graph.pinning)
    assert h.tolist() == [1, 1, 2, 2, 2]
    # the designer's knowledge is 15 % off on the backlash and 20 % on the gain
    nom = scn.nominal[0]
    assert nom.actuator.gap_right == pytest.approx(0.85 * 0.30)
    assert nom.gain == pytest.approx(1.2 * 1.2)


def test_variants_differ_from_default_only_where_named() -> None:
    base = scenarios.get("default")
    nd = scenarios.get("no-delay")
    assert all(d == 0.0 for a in nd.agents for d in a.delays)
    assert [a.drift for a in nd.agents] == [a.drift for a in base.agents]
    nb = scenarios.get("no-backlash")
    assert {a.actuator.kind for a in nb.agents} == {"none"}
    assert [a.delays for a in nb.agents] == [a.delays for a in base.agents]
    nom = scenarios.get("nominal")
    assert {a.actuator.kind for a in nom.agents} == {"none"}
    assert all(d == 0.0 for a in nom.agents for d in a.delays)
    assert scenarios.get("comm-delay").comm.model == "uniform"
    assert {a.actuator.kind for a in scenarios.get("pi-actuator").agents} == {"pi"}
    homo = scenarios.get("homogeneous")
    assert len({(a.order, a.gain, a.drift) for a in homo.agents}) == 1


def test_large_scenarios_are_fixed_and_leader_rooted() -> None:
    a, b = scenarios.get("large-20"), scenarios.get("large-20")
    assert a == b
    assert a.size == 20
    assert scenarios.get("large-100").size == 100
    assert max(np.asarray(a.graph.adjacency).sum(axis=1)) <= 3


def test_unknown_scenario_name() -> None:
    with pytest.raises(ValueError, match="unknown scenario 'nope'"):
        scenarios.get("nope")


def test_overrides_flat_and_unknown() -> None:
    scn = scenarios.get("default")
    out = apply_overrides(scn, {"substeps": 1, "lambda_u": 0.0, "model": "jitter"})
    assert out.sim.substeps == 1
    assert out.reward.lambda_u == 0.0
    assert out.comm.model == "jitter"
    with pytest.raises(TypeError, match="'substepz'"):
        apply_overrides(scn, {"substepz": 1})


def _agent(**changes: object) -> AgentConfig:
    base = scenarios.get("default").agents[0]
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: _agent(delays=(-0.1, 0.2)), "delays"),
        (lambda: _agent(delays=(0.1,)), "delays"),
        (lambda: _agent(x0=(0.0, 0.0, 0.0)), "x0"),
        (lambda: _agent(order=0), "order"),
        (lambda: _agent(gain=-1.0), "gain"),
        (lambda: _agent(drift=((Term(coef=1.0, state=2),), ())), "drift"),
        (lambda: ActuatorConfig(kind="magic"), "kind"),
        (lambda: ActuatorConfig(gap_right=-0.1), "gap_right"),
        (
            lambda: ActuatorConfig(kind="pi", pi_thresholds=(0.2, 0.1, 0.3, 0.4, 0.5)),
            "pi_thresholds",
        ),
        (lambda: SimConfig(dt=0.0), "dt"),
        (lambda: SimConfig(dt=-1e-3), "dt"),
        (lambda: SimConfig(substeps=0), "substeps"),
        (lambda: CommConfig(model="carrier-pigeon"), "model"),
        (lambda: CommConfig(delay_min=0.2, delay_max=0.1), "delay_max"),
        (lambda: GraphConfig(adjacency=((1.0,),), pinning=(1.0,)), "adjacency"),
        (
            lambda: GraphConfig(adjacency=((0.0, 1.0), (0.0, 0.0)), pinning=(1.0,)),
            "pinning",
        ),
        (lambda: LeaderConfig(kind="sawtooth"), "kind"),
        (lambda: Sinusoid(state=0, amplitude=1.0, freq=1.0), "state"),
        (lambda: NoiseBand(state=1, std=-1.0), "std"),
    ],
)
def test_invalid_configs_name_the_field(make: object, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        make()  # type: ignore[operator]


def test_delay_beyond_tau_max_is_rejected() -> None:
    scn = scenarios.get("default")
    agents = (_agent(delays=(0.6, 0.2)), *scn.agents[1:])
    with pytest.raises(ValueError, match="state_delay_max"):
        scn.replace(agents=agents)


def test_unreachable_follower_is_named() -> None:
    scn = scenarios.get("default")
    adj = [list(r) for r in scn.graph.adjacency]
    adj[2] = [0, 0, 0, 0, 0]  # WMR loses its in-links; 3 <-> 4 cycle keeps QUAD-A
    adj[3] = [0, 0, 0, 0, 0]
    pin = (1.0, 0.0, 0.0, 0.0, 0.0)
    graph = GraphConfig(adjacency=tuple(map(tuple, adj)), pinning=pin)
    with pytest.raises(ValueError, match=r"follower_2 \(WMR\).*follower_3 \(QUAD-A\)"):
        scn.replace(graph=graph)


def test_mismatched_lengths_are_rejected() -> None:
    scn = scenarios.get("default")
    with pytest.raises(ValueError, match="nominal"):
        scn.replace(nominal=scn.nominal[:-1])
    with pytest.raises(ValueError, match="graph"):
        scn.replace(agents=scn.agents[:-1], nominal=scn.nominal[:-1])
