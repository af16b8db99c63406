"""Config validation, overrides, JSON round trip and the scenario registry."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from masenv import scenarios
from masenv.simulator.compile import compile_scenario
from masenv.simulator.config import (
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
    scenario_from_dict,
    scenario_from_json,
    scenario_to_json,
)
from masenv.simulator.layout import ObsLayout


@pytest.mark.parametrize("name", scenarios.names())
def test_every_scenario_builds_and_round_trips(name: str) -> None:
    scn = scenarios.get(name)
    again = scenario_from_json(scenario_to_json(scn))
    assert again == scn
    assert scenario_to_json(again) == scenario_to_json(scn)
    p = compile_scenario(scn)
    assert p.n_agents == scn.size
    assert ObsLayout.for_scenario(scn).size == len(ObsLayout.for_scenario(scn).names())


def test_default_matches_the_model_table() -> None:
    """The default scenario is the table of docs/model.md §10.1."""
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


def test_large_scenarios_are_fixed_by_their_seed() -> None:
    from masenv.scenarios import variants

    a = scenarios.get("large-20")
    assert a == variants.large(20, scenarios.LARGE_SEEDS[20])  # fixed configuration
    assert a != variants.large(20, scenarios.LARGE_SEEDS[20] + 1)  # seed matters
    assert max(np.asarray(a.graph.adjacency).sum(axis=1)) <= 3
    assert len({ag.kind for ag in scenarios.get("large-100").agents}) == 3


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


# ------------------------------------------ hardening: named errors, ranges
DEFAULT = scenarios.get("default")


@pytest.mark.parametrize(
    ("overrides", "exc", "pattern"),
    [
        # validated but gave NaN/inf downstream
        ({"state_bound": 1.7e308}, ValueError, r"SimConfig\.state_bound: must be in "),
        ({"x0_std": 1e160}, ValueError, r"SimConfig\.x0_std: must be in \[0, 1e\+06\]"),
        ({"obs_clip": 1e39}, ValueError, r"SimConfig\.obs_clip: must be in \(0, "),
        ({"rise_time": 1e-170, "kind": "step"}, ValueError, r"rise_time: must be in"),
        ({"slope": 1e308, "kind": "ramp"}, ValueError, r"LeaderConfig\.slope"),
        # crashed with OverflowError / MemoryError
        ({"horizon": 1.7e308}, ValueError, r"SimConfig\.horizon: must be in \(0, "),
        ({"hold": 1e300}, ValueError, r"CommConfig\.hold: must be in \(0, 86400\] s"),
        ({"dt": 1e-300}, ValueError, r"SimConfig\.dt: must be in \[1e-05, 0\.1\] s"),
        ({"dt": 1e-12}, ValueError, r"SimConfig\.dt: must be in \[1e-05, 0\.1\] s"),
        ({"state_delay_max": 1e300}, ValueError, r"state_delay_max: must be in \[0"),
        ({"delay_max": 1e300}, ValueError, r"CommConfig\.delay_max: must be in"),
        ({"delay_max": 1e4}, ValueError, r"CommConfig\.delay_max: must be in"),
        # wrong kinds
        ({"message_dim": True}, TypeError, r"CommConfig\.message_dim: expected an int"),
        ({"substeps": True}, TypeError, r"SimConfig\.substeps: expected an int"),
        ({"substeps": 2.0}, TypeError, r"SimConfig\.substeps: expected an int"),
        ({"dt": "2e-3"}, TypeError, r"SimConfig\.dt: expected a number, got str"),
        ({"dt": None}, TypeError, r"SimConfig\.dt: expected a number"),
        ({"sim": None}, TypeError, r"Scenario\.sim: expected SimConfig, got NoneType"),
        ({"leader": None}, TypeError, r"Scenario\.leader: expected LeaderConfig"),
        ({"graph": None}, TypeError, r"Scenario\.graph: expected GraphConfig"),
        ({"reward": None}, TypeError, r"Scenario\.reward: expected RewardConfig"),
        ({"agents": None}, TypeError, r"Scenario\.agents: expected a sequence"),
        ({"amplitudes": "abc"}, TypeError, r"LeaderConfig\.amplitudes: expected a seq"),
        ({"amplitudes": (1.0, "x")}, TypeError, r"amplitudes\[1\]: expected a number"),
        ({"lambda_c": np.nan}, ValueError, r"RewardConfig\.lambda_c: must be finite"),
    ],
)
def test_bad_overrides_raise_named_errors(
    overrides: dict, exc: type, pattern: str
) -> None:
    with pytest.raises(exc, match=pattern):
        apply_overrides(DEFAULT, overrides)


def test_weights_above_float32_are_rejected() -> None:
    big = float(np.finfo(np.float32).max) * 10
    adj = [list(r) for r in DEFAULT.graph.adjacency]
    adj[1][0] = big
    with pytest.raises(ValueError, match=r"GraphConfig\.adjacency\[1\]\[0\]: must be"):
        GraphConfig(adjacency=adj, pinning=DEFAULT.graph.pinning)
    with pytest.raises(ValueError, match=r"GraphConfig\.pinning\[0\]: must be in"):
        GraphConfig(adjacency=DEFAULT.graph.adjacency, pinning=(big, 0, 0, 1, 0))


def test_term_flags_and_states_are_typed() -> None:
    with pytest.raises(TypeError, match=r"Term\.delayed: expected true or false"):
        Term(coef=1.0, delayed="")
    with pytest.raises(TypeError, match=r"Term\.state: expected an int"):
        Term(coef=1.0, state=1.0)
    with pytest.raises(TypeError, match=r"Term\.kind: expected a string"):
        Term(coef=1.0, kind=None)
    assert Term(coef=1.0, delayed=np.bool_(True)).delayed is True


def test_numpy_numbers_are_numbers_and_stored_as_python_values() -> None:
    sim = SimConfig(dt=np.float32(0.01), substeps=np.int64(2), horizon=np.float64(1))
    assert type(sim.dt) is float
    assert sim.dt == float(np.float32(0.01))
    assert type(sim.substeps) is int
    assert sim.substeps == 2
    assert sim.max_steps == 50
    leader = LeaderConfig(amplitudes=np.array([2.0]), freqs=[np.float32(0.5)])
    assert leader.amplitudes == (2.0,)
    assert type(leader.freqs[0]) is float
    # equal configs whatever the number types they were built from
    assert scenario_from_json(scenario_to_json(DEFAULT.replace(sim=sim))).sim == sim


def test_frequency_above_nyquist_and_rise_below_dt_are_rejected() -> None:
    with pytest.raises(ValueError, match=r"Scenario\.leader\.freqs\[0\]: .*Nyquist"):
        apply_overrides(DEFAULT, {"freqs": (2000.0,)})  # pi / 2 ms = 1571 rad/s
    with pytest.raises(ValueError, match=r"Scenario\.leader\.rise_time: .*plant step"):
        apply_overrides(DEFAULT, {"kind": "step", "rise_time": 1e-4})


def test_history_rings_are_bounded_before_allocation() -> None:
    # 0.8 s at dt = 0.1 ms: 8003 slots per state, fine alone ...
    sim = SimConfig(dt=1e-4, state_delay_max=0.8, horizon=1.0)
    assert sim.state_delay_max == 0.8
    # ... but 10 s at 0.1 ms needs 100003 slots > 65536
    with pytest.raises(ValueError, match=r"SimConfig\.state_delay_max: .*ring slots"):
        SimConfig(dt=1e-4, state_delay_max=10.0)
    # and 200 third-order agents x 8003 slots exceed the per-env entry budget
    many = scenarios.random_scenario(200, 0, pinned=20)
    with pytest.raises(ValueError, match=r"Scenario\.sim: the history buffers need"):
        many.replace(sim=sim)


@pytest.mark.parametrize("kind", ["backlash", "pi", "hysteresis"])
def test_pi_operator_lengths_must_pair_for_every_kind(kind: str) -> None:
    thresholds = (0.05, 0.10, 0.15, 0.20, 0.25, 0.30)
    with pytest.raises(ValueError, match=r"ActuatorConfig\.pi_weights: length 5"):
        ActuatorConfig(kind=kind, pi_thresholds=thresholds)
    with pytest.raises(ValueError, match=r"ActuatorConfig\.pi_weights: length 6"):
        ActuatorConfig(kind=kind, pi_weights=(0.1,) * 6)


def test_hysteresis_needs_c_above_b1() -> None:
    with pytest.raises(ValueError, match=r"ActuatorConfig\.hyst_b1: must be < hyst_c"):
        ActuatorConfig(kind="hysteresis", hyst_c=0.3, hyst_b1=0.345)
    ActuatorConfig(kind="backlash", hyst_c=0.3, hyst_b1=0.345)  # unused: accepted


def test_rejected_override_leaves_the_scenario_unchanged() -> None:
    before = scenario_to_json(DEFAULT)
    with pytest.raises(ValueError, match="dt"):
        apply_overrides(DEFAULT, {"dt": 1e-12, "substeps": 1})
    assert scenario_to_json(DEFAULT) == before


# ------------------------------------------------------------------------ JSON
def _data() -> dict:
    return json.loads(scenario_to_json(DEFAULT))


@pytest.mark.parametrize(
    ("mutate", "exc", "pattern"),
    [
        (lambda d: d.update(reward=None), TypeError, r"^Scenario\.reward: expected an"),
        (lambda d: d.update(sim=[]), TypeError, r"^Scenario\.sim: expected an object"),
        (lambda d: d.update(leader="sine"), TypeError, r"^Scenario\.leader: expected"),
        (
            lambda d: d.update(agents={}),
            TypeError,
            r"^Scenario\.agents: expected a list",
        ),
        (
            lambda d: d["agents"][2]["actuator"].update(slope="abc"),
            TypeError,
            r"^Scenario\.agents\[2\]\.actuator\.slope: expected a number",
        ),
        (
            lambda d: d["agents"][2]["actuator"].update(slope=-1.0),
            ValueError,
            r"^Scenario\.agents\[2\]\.actuator\.slope: must be in \(0, 1000\]",
        ),
        (
            lambda d: d["agents"][1]["drift"][1][0].update(delayed=""),
            TypeError,
            r"^Scenario\.agents\[1\]\.drift\[1\]\[0\]\.delayed: expected true or",
        ),
        (
            lambda d: d["sim"].update(substepz=3),
            TypeError,
            r"^Scenario\.sim: unknown field\(s\) \['substepz'\]",
        ),
        (
            lambda d: d["agents"][0].pop("gain"),
            TypeError,
            r"^Scenario\.agents\[0\]: missing field\(s\) \['gain'\]",
        ),
        (
            lambda d: d["comm"].update(__type__="SimConfig"),
            TypeError,
            r"^Scenario\.comm\.__type__: expected 'CommConfig', got 'SimConfig'",
        ),
        (
            lambda d: d["graph"]["adjacency"][1].__setitem__(0, [1.0]),
            TypeError,
            r"^Scenario\.graph\.adjacency\[1\]\[0\]: expected a scalar",
        ),
        (
            lambda d: d["sim"].update(horizon=1e300),
            ValueError,
            r"^Scenario\.sim\.horizon: must be in \(0, 86400\] s",
        ),
        (
            lambda d: d["graph"].update(pinning=[0, 0, 0, 0, 0]),
            ValueError,
            r"^Scenario\.graph: the leader does not reach",
        ),
    ],
)
def test_json_errors_name_the_path(mutate, exc: type, pattern: str) -> None:
    data = _data()
    mutate(data)
    with pytest.raises(exc, match=pattern):
        scenario_from_dict(data)


def _strip_tags(obj):
    if isinstance(obj, dict):
        return {k: _strip_tags(v) for k, v in obj.items() if k != "__type__"}
    if isinstance(obj, list):
        return [_strip_tags(v) for v in obj]
    return obj


def test_hand_written_json_without_tags_and_with_defaults() -> None:
    data = _strip_tags(_data())
    for section in ("leader", "comm", "sim", "reward"):
        data.pop(section)  # defaults, as a user would omit them
    data["sim"] = {"horizon": 12.5}
    scn = scenario_from_dict(data)
    assert scn.sim.horizon == 12.5
    assert scn.agents == DEFAULT.agents
    assert scn.comm == CommConfig()
    with pytest.raises(TypeError, match=r"^Scenario: expected an object"):
        scenario_from_dict([])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^Scenario: invalid JSON"):
        scenario_from_json("{not json")


# -------------------------------------------------------------------- resolver
def test_resolve_names_files_and_neither(tmp_path) -> None:
    assert scenarios.resolve("default") == DEFAULT
    assert scenarios.resolve(DEFAULT) is DEFAULT
    custom = DEFAULT.replace(name="mine", sim=dataclasses.replace(DEFAULT.sim, dt=1e-3))
    path = tmp_path / "mine.json"
    path.write_text(scenario_to_json(custom))
    assert scenarios.resolve(str(path)) == custom
    assert scenarios.resolve(path) == custom
    with pytest.raises(ValueError, match=r"unknown scenario 'nope': not a registered"):
        scenarios.resolve("nope")
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(
        ValueError, match=r"scenario file .*bad\.json: Scenario: invalid"
    ):
        scenarios.resolve(bad)
    data = json.loads(scenario_to_json(custom))
    data["sim"]["dt"] = "fast"
    bad.write_text(json.dumps(data))
    with pytest.raises(TypeError, match=r"bad\.json: Scenario\.sim\.dt: expected a"):
        scenarios.resolve(bad)
    with pytest.raises(TypeError, match=r"scenario: expected a name"):
        scenarios.resolve(3)  # type: ignore[arg-type]
