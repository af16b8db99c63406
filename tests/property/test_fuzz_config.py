"""Fuzzed keyword overrides and scenario JSON mutations (hypothesis).

Property: every input either raises a ValueError/TypeError whose message starts with
the path of a real config field (``SimConfig.dt: ...``, ``Scenario.agents[2].
actuator.slope: ...``), or builds an env whose observations, rewards, infos and
global state stay finite over a full short episode (random actions, so some
episodes diverge: divergence must end the episode, never produce NaN). No other
exception (OverflowError, MemoryError, ZeroDivisionError, AttributeError, ...) may
escape. The example budget is CI-sized and derandomised (a fixed seed).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import re
from collections.abc import Iterator
from typing import Any

import numpy as np
from hypothesis import HealthCheck, currently_in_test_context, event, given, settings
from hypothesis import strategies as st

import masenv
from masenv import scenarios
from masenv.simulator import config
from masenv.simulator.config import (
    COMM_MODELS,
    LEADER_KINDS,
    CommConfig,
    LeaderConfig,
    RewardConfig,
    SimConfig,
    scenario_from_dict,
    scenario_to_dict,
)

#: Env steps of the short episode each accepted input runs.
EPISODE = 12
SETTINGS = settings(
    max_examples=300,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)

#: ``Owner.field[...]...: message`` where Owner is a config class and field a field.
_PATH = re.compile(r"^(?P<owner>[A-Za-z]+)(?P<rest>(\.[A-Za-z_]\w*|\[\d+\])+): ")
_SECTIONS = {"sim": SimConfig, "reward": RewardConfig, "comm": CommConfig}
_SECTIONS["leader"] = LeaderConfig
_FLAT = {f.name: cls for cls in _SECTIONS.values() for f in dataclasses.fields(cls)}

ODD_VALUES = [
    None,
    True,
    False,
    "",
    "abc",
    [],
    [1.0, "x"],
    {},
    math.nan,
    math.inf,
    -math.inf,
    1e308,
    1.7e308,
    1e160,
    -1e160,
    1e-300,
    1e-170,
    1e-12,
    0,
    -1,
    2**64,
    10**400,
    np.float32(0.01),
    np.int64(3),
    np.array(2.0),
    np.bool_(True),
]


def _field_exists(owner: str, rest: str) -> bool:
    """Whether ``Owner.a[1].b`` names a real (nested) config field."""
    cls = getattr(config, owner, None)
    if owner == "Scenario":
        cls = config.Scenario
    if cls is None or not dataclasses.is_dataclass(cls):
        return False
    name = re.match(r"\.([A-Za-z_]\w*)", rest)
    if name is None:
        return False
    return name.group(1) in {"__type__"} | {f.name for f in dataclasses.fields(cls)}


#: ``Owner[.path]: unknown field(s) [...]`` / ``missing field(s) [...]``: the
#: message names the offending keys of the object at that path.
_KEYS = re.compile(r"^[A-Za-z]+(\.[A-Za-z_]\w*|\[\d+\])*: (unknown|missing) field")


def names_a_field(exc: Exception) -> bool:
    msg = str(exc)
    if msg.startswith("unknown scenario override") or _KEYS.match(msg):
        return True
    m = _PATH.match(msg)
    return m is not None and _field_exists(m.group("owner"), m.group("rest"))


def _scaled(default: float) -> st.SearchStrategy[float]:
    """The default times 10**e, e in [-2, 2] (mostly plausible, some out of range)."""
    return st.floats(-2, 2).map(lambda e: (default or 0.01) * 10**e)


def _numbers(default: Any) -> st.SearchStrategy[Any]:
    """Plausible values near a field's default (often), and the odd ones."""
    odd = st.sampled_from(ODD_VALUES)
    if isinstance(default, bool):
        return st.one_of(st.booleans(), odd)
    if isinstance(default, int):
        return st.one_of(st.integers(0, max(2 * default + 3, 12)), odd)
    if isinstance(default, float):
        return st.one_of(
            _scaled(default),
            _scaled(default),
            _scaled(default).map(lambda v: -v),
            st.floats(allow_nan=True, allow_infinity=True),
            odd,
        )
    if isinstance(default, tuple):
        elem = st.one_of(st.floats(-2, 2), st.sampled_from(ODD_VALUES))
        return st.one_of(
            st.lists(elem, min_size=0, max_size=4).map(tuple),
            st.sampled_from(ODD_VALUES),
        )
    return st.sampled_from(ODD_VALUES)


def _value_for(key: str) -> st.SearchStrategy[Any]:
    if key == "kind":
        return st.one_of(st.sampled_from(LEADER_KINDS), st.sampled_from(ODD_VALUES))
    if key == "model":
        return st.one_of(st.sampled_from(COMM_MODELS), st.sampled_from(ODD_VALUES))
    cls = _FLAT[key]
    return _numbers(getattr(cls(), key))


@st.composite
def overrides(draw: st.DrawFn) -> dict[str, Any]:
    keys = draw(
        st.lists(
            st.sampled_from([*_FLAT, "sim", "leader", "graph", "agents", "nope"]),
            min_size=1,
            max_size=3,
            unique=True,
        )
    )
    out: dict[str, Any] = {}
    for key in keys:
        if key in _FLAT:
            out[key] = draw(_value_for(key))
        else:
            out[key] = draw(st.sampled_from(ODD_VALUES))
    return out


def _finite(value: Any) -> bool:
    if isinstance(value, (str, bytes, bool, np.bool_)) or value is None:
        return True
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return all(_finite(v) for v in value)
    arr = np.asarray(value)
    if arr.dtype.kind in "iub":
        return True
    return bool(np.all(np.isfinite(arr)))


def run_episode(env: Any, seed: int) -> None:
    """A full episode (at most EPISODE steps) with random actions; all finite."""
    rng = np.random.default_rng(seed)
    obs, infos = env.reset(seed=seed)
    assert _finite(obs)
    assert _finite(infos)
    while env.agents:
        actions = {
            a: rng.uniform(-1.0, 1.0, env.action_space(a).shape) for a in env.agents
        }
        obs, rew, _, _, infos = env.step(actions)
        assert _finite(obs), obs
        assert _finite(rew), rew
        assert _finite(infos), infos
        assert _finite(env.state())
        for a, o in obs.items():
            space = env.observation_space(a)
            assert np.all(np.isfinite(space.low))
            assert np.all(np.isfinite(space.high))
            assert o.dtype == np.float32


def _event(text: str) -> None:
    if currently_in_test_context():  # statistics: --hypothesis-show-statistics
        event(text)


def _accept_or_named_error(build: Any) -> Any:
    """``build()``, or None if it raised a ValueError/TypeError naming a field."""
    error: Exception | None = None
    try:
        env = build()
    except (ValueError, TypeError) as exc:
        error = exc
    else:
        _event("accepted: episode run")
        return env
    _event(f"rejected: {type(error).__name__}")
    assert names_a_field(error), f"{type(error).__name__} names no field: {error}"
    return None


@SETTINGS
@given(overrides(), st.integers(0, 2**32 - 1))
def test_fuzzed_overrides_error_or_finite_episode(
    kw: dict[str, Any], seed: int
) -> None:
    def build() -> Any:
        return masenv.parallel_env("default", max_cycles=EPISODE, **kw)

    env = _accept_or_named_error(build)
    if env is not None:
        run_episode(env, seed)


# ---------------------------------------------------------------- JSON mutations
BASES = {name: scenario_to_dict(scenarios.get(name)) for name in ("default",)}
BASES["pi-actuator"] = scenario_to_dict(scenarios.get("pi-actuator"))
BASES["comm-delay"] = scenario_to_dict(scenarios.get("comm-delay"))


def _paths(obj: Any, prefix: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    """Every path (sequence of keys / indices) to a value inside JSON data."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield (*prefix, k)
            yield from _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield (*prefix, i)
            yield from _paths(v, (*prefix, i))


PATHS = {name: list(_paths(data)) for name, data in BASES.items()}
ODD_JSON = st.one_of(
    st.sampled_from(
        [v for v in ODD_VALUES if not isinstance(v, np.generic | np.ndarray)]
    ),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**65), 2**65),
    st.sampled_from([10**400, -(10**400)]),  # ints beyond the float range
    st.sampled_from(["__delete__", "__unknown_key__", "__wrong_type_tag__"]),
)


def _json_value(current: Any) -> st.SearchStrategy[Any]:
    """A plausible change of a numeric leaf (often), or an odd value."""
    if _is_number(current):
        near = _scaled(float(current))
        return st.one_of(near, near, near.map(lambda v: -v), ODD_JSON)
    return ODD_JSON


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _get(data: Any, path: tuple[Any, ...]) -> Any:
    for key in path:
        data = data[key]
    return data


def _mutate(data: dict[str, Any], path: tuple[Any, ...], value: Any) -> None:
    parent = data
    for key in path[:-1]:
        parent = parent[key]
    last = path[-1]
    if value == "__delete__":
        if isinstance(parent, dict):
            del parent[last]
        else:
            del parent[last]
    elif value == "__unknown_key__":
        if isinstance(parent, dict):
            parent["surprise"] = 1.0
        else:
            parent.append(1.0)
    elif value == "__wrong_type_tag__":
        if isinstance(parent, dict):
            parent["__type__"] = "SimConfig"
        else:
            parent[last] = {"__type__": "Term"}
    else:
        parent[last] = value


@SETTINGS
@given(
    st.sampled_from(sorted(BASES)),
    st.data(),
    st.integers(0, 2**32 - 1),
)
def test_fuzzed_json_error_or_finite_episode(
    name: str, data: st.DataObject, seed: int
) -> None:
    doc = copy.deepcopy(BASES[name])
    for _ in range(data.draw(st.integers(1, 2))):
        paths = list(_paths(doc))
        numeric = [p for p in paths if _is_number(_get(doc, p))]
        # mostly numeric leaves (plausible changes run episodes), any path else
        pool = data.draw(st.sampled_from([numeric, numeric, numeric, paths]))
        path = data.draw(st.sampled_from(pool))
        _mutate(doc, path, data.draw(_json_value(_get(doc, path))))
    text = json.dumps(doc)  # JSON text as a user would store it (NaN literals ok)

    def build() -> Any:
        scn = scenario_from_dict(json.loads(text))
        return masenv.parallel_env(scn, max_cycles=EPISODE)

    env = _accept_or_named_error(build)
    if env is not None:
        run_episode(env, seed)


def test_the_classifier_on_known_inputs() -> None:
    """Known good inputs build, known bad ones are rejected with a named field
    (``--hypothesis-show-statistics`` shows the split of the fuzzed inputs)."""
    accepted = rejected = 0
    for kw in ({"dt": 1e-3}, {"dt": 1e-300}, {"noise_std": 1e-3}, {"substeps": True}):
        env = _accept_or_named_error(lambda kw=kw: masenv.parallel_env(**kw))
        accepted += env is not None
        rejected += env is None
    assert (accepted, rejected) == (2, 2)
    assert PATHS["default"]  # the JSON mutation has paths to choose from
