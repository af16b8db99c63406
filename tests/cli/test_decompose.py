"""Error decomposition (``masenv bench --decompose``) and the backlash family.

Known answers: on a plant without backlash the actuator shares are exactly zero
(the ideal-actuator and oracle rows then run the very same closed loop as the
nocomp row); the shares telescope to one; the oracle rows never enter the fair
comparison; the privileged neighbour channel changes the closed loop only in its
own row. Behaviour: on the backlash family the backlash share is at least 50 %
(the backlash study's premise), on ``default`` it is small and the consensus
chain dominates.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math

import numpy as np
import pytest

import controllers
from agents.rollout import rollout
from agents.scripted import ScriptedPolicy
from masenv import scenarios
from masenv.scenarios import backlash
from train.bench import decompose, pipeline, scoring
from train.bench import settings as bench_settings
from train.cli import main

FAMILY = (
    "backlash-wide-drift",
    "backlash-asym",
    "backlash-unknown",
    "backlash-pi-mismatch",
)


def test_no_backlash_has_zero_actuator_shares():
    dec = decompose.decompose("no-backlash", seeds=(100,), horizon=4.0)
    rows = dec.rows
    assert rows["ideal-actuator"]["rms"] == rows["nocomp"]["rms"]
    assert dec.shares["backlash"] == 0.0
    assert dec.shares["inverse"] == pytest.approx(0.0, abs=1e-12)
    total = dec.shares["backlash"] + dec.shares["chain"] + dec.shares["rest"]
    assert total == pytest.approx(1.0, abs=1e-12)
    for j in range(len(dec.agents)):
        parts = [dec.agent_shares[k][j] for k in ("backlash", "chain", "rest")]
        assert sum(parts) == pytest.approx(1.0, abs=1e-12)


def test_rows_are_marked_and_fair_rows_match_the_bench():
    seeds, horizon = (100, 101), 4.0
    dec = decompose.decompose("default", seeds=seeds, horizon=horizon)
    privileged = {k for k, v in dec.rows.items() if v["privileged"]}
    assert privileged == {"oracle-inverse", "ideal-actuator", "ideal+neighbours"}
    assert set(dec.to_dict()["fair_rows"]) & privileged == set()
    cfg = bench_settings.BenchConfig(
        scenario="default",
        controllers=("atcbaic-nocomp", "atcbaic"),
        seeds=seeds,
        horizon=horizon,
        progress=False,
        figures=False,
    )
    doc, _ = pipeline.run(cfg)
    for row, ctrl in (("nocomp", "atcbaic-nocomp"), ("identified", "atcbaic")):
        bench = [
            doc["controllers"][ctrl]["agents"][a]["rms"]["mean"] for a in doc["agents"]
        ]
        np.testing.assert_allclose(dec.rows[row]["rms"], bench, rtol=0, atol=0)


def test_oracle_scenarios_change_one_thing():
    scn = scenarios.get("backlash-wide-drift")
    orc = decompose.oracle_scenario(scn)
    assert orc.agents == scn.agents
    assert [n.actuator for n in orc.nominal] == [a.actuator for a in scn.agents]
    assert [n.gain for n in orc.nominal] == [n.gain for n in scn.nominal]
    ideal = decompose.ideal_scenario(scn)
    assert ideal.nominal == scn.nominal
    assert {a.actuator.kind for a in ideal.agents} == {"none"}
    for a, b in zip(ideal.agents, scn.agents, strict=True):
        assert dataclasses.replace(a, actuator=b.actuator) == b


def test_neighbour_oracle_is_exact_on_a_rate_known_case():
    """A static leader and a graph chain at rest: the true rates are 0, the outputs
    are the initial ones; the oracle writes exactly those into the message slots."""
    scn = scoring.bench_scenario("default", 0.01, x0_std=0.0)
    seen: list[np.ndarray] = []
    real_make = controllers.make

    class Spy:
        def __init__(self, inner):
            self.inner, self.name = inner, inner.name

        def reset(self, n):
            self.inner.reset(n)

        def act(self, obs):
            seen.append(obs.copy())
            return self.inner.act(obs)

    def spy_make(name, ctx, **kw):
        return Spy(real_make(name, ctx, **kw))

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(controllers, "make", spy_make)
        decompose.neighbour_oracle_rollout(scn, [0])
    layout = decompose._with_messages(scn)
    from masenv.simulator.layout import ObsLayout

    lay = ObsLayout.for_scenario(layout)
    first = seen[0][0]
    scale = scn.comm.message_scale
    x0 = [a.x0[0] for a in scn.agents]
    # follower 2 (WMR) hears followers 1 and 3 (paper graph), in that slot order
    assert first[2, lay.neighbour(0) + 2] * scale == pytest.approx(x0[1])
    assert first[2, lay.neighbour(1) + 2] * scale == pytest.approx(x0[3])
    assert first[2, lay.neighbour(0) + 3] == 0.0  # no rate before the first step


@pytest.mark.parametrize("name", FAMILY)
def test_backlash_family_is_backlash_dominant(name):
    """Premise: backlash share >= 50 % of ATCBAIC-nocomp's RMS (validation seed,
    the bench's 40 s horizon and window; the neighbour row is not needed)."""
    dec = decompose.decompose(name, seeds=(100,), horizon=40.0, neighbours=False)
    assert dec.shares["backlash"] >= 0.5, decompose.markdown(dec)
    assert math.isnan(dec.shares["chain"])


def test_default_is_not_backlash_dominant():
    dec = decompose.decompose("default", seeds=(100,), horizon=40.0)
    assert dec.shares["backlash"] < 0.2
    assert dec.shares["chain"] > 0.3


def test_family_scenarios_document_their_knowledge():
    unknown = scenarios.get("backlash-unknown")
    for nom, a in zip(unknown.nominal, unknown.agents, strict=True):
        assert nom.actuator.gap_right == nom.actuator.gap_left == 0.0
        assert nom.actuator.slope == 1.0
        assert a.actuator.gap_right > 1.0  # wide gaps, unknown to the designer
    pi = scenarios.get("backlash-pi-mismatch")
    assert {a.actuator.kind for a in pi.agents} == {"pi"}
    assert {n.actuator.kind for n in pi.nominal} == {"backlash"}
    eq = backlash.pi_equivalent(pi.agents[0].actuator)
    assert eq.slope == pytest.approx(1.0)
    asym = scenarios.get("backlash-asym")
    for nom, a in zip(asym.nominal, asym.agents, strict=True):
        width = a.actuator.gap_right - a.actuator.gap_left
        assert nom.actuator.gap_right - nom.actuator.gap_left == pytest.approx(width)
        assert nom.actuator.gap_right == -nom.actuator.gap_left
    wide = backlash.wide_drift(6.0)
    assert wide.agents[0].actuator.gap_right == pytest.approx(0.3 * 6.0)


def test_bench_decompose_cli(tmp_path):
    out = tmp_path / "res"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(
            [
                "bench",
                "--scenario",
                "no-backlash",
                "--controllers",
                "atcbaic",
                "--seeds",
                "100",
                "--horizon",
                "2",
                "--out",
                str(out),
                "--no-figures",
                "--no-progress",
                "--decompose",
            ]
        )
    assert code == 0
    text = buf.getvalue()
    assert "Error decomposition on no-backlash" in text
    assert "| oracle-inverse | ORACLE |" in text
    doc = json.loads((out / "results.json").read_text())
    assert list(doc["controllers"]) == ["atcbaic"]  # oracles stay out of the table
    assert doc["decomposition"]["shares"]["backlash"] == 0.0
    assert "Error decomposition" in (out / "results.md").read_text()


def test_decomposition_rollout_of_fair_rows_uses_the_plain_bench_path():
    """The nocomp row is the bench's own rollout (no oracle code on its path)."""
    scn = scoring.bench_scenario("backlash-unknown", 2.0)
    ctx = controllers.ControlContext.from_scenario(scn)
    ro = rollout(scn, ScriptedPolicy(controllers.make("atcbaic-nocomp", ctx)), [100])
    dec = decompose.decompose("backlash-unknown", seeds=(100,), horizon=2.0)
    per = scoring.evaluate(scn, ro, (1.0, 2.0))
    np.testing.assert_array_equal(
        np.nanmean(per["rms"], axis=0), dec.rows["nocomp"]["rms"]
    )


def test_decompose_runs_in_seed_chunks_with_the_same_result(monkeypatch):
    """``--decompose`` honours ``--chunk-size``: no batch holds more seeds than the
    chunk (memory bounded in seeds), and the result is that of one batch, bit for
    bit (every per-seed metric is kept and averaged at the end)."""
    seeds, horizon = (100, 101, 102), 2.0
    whole = decompose.decompose("default", seeds=seeds, horizon=horizon)
    batches: list[int] = []
    real_rollout, real_oracle = decompose_rollouts()

    def counting_rollout(scn, policy, part, *a, **kw):
        batches.append(len(part))
        return real_rollout(scn, policy, part, *a, **kw)

    def counting_oracle(scn, part):
        batches.append(len(part))
        return real_oracle(scn, part)

    monkeypatch.setattr("agents.rollout.rollout", counting_rollout)
    monkeypatch.setattr(decompose, "neighbour_oracle_rollout", counting_oracle)
    parts = decompose.decompose("default", seeds=seeds, horizon=horizon, chunk_size=2)
    assert batches
    assert max(batches) == 2
    assert sum(batches) == len(seeds) * len(parts.rows)
    assert json.dumps(parts.to_dict()) == json.dumps(whole.to_dict())


def decompose_rollouts():
    """The real rollout functions the decomposition calls."""
    import agents.rollout

    return agents.rollout.rollout, decompose.neighbour_oracle_rollout


def test_bench_passes_its_chunk_size_to_the_decomposition(monkeypatch):
    seen: dict[str, int] = {}

    def fake(*args, chunk_size, **kw):
        seen["chunk_size"] = chunk_size
        raise SystemExit(0)

    monkeypatch.setattr(pipeline, "decompose", fake)
    cfg = bench_settings.BenchConfig(
        controllers=("pid",), seeds=(100,), horizon=1.0, decompose=True, chunk_size=3
    )
    with pytest.raises(SystemExit):
        pipeline.attach_decomposition(cfg, {"window": [0.5, 1.0]})
    assert seen == {"chunk_size": 3}


def test_decompose_chunk_size_is_checked_before_any_run():
    with pytest.raises(ValueError, match="chunk_size"):
        decompose.decompose("default", seeds=(100,), horizon=1.0, chunk_size=0)
