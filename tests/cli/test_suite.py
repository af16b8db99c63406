"""``masenv bench --suite heldout``: the conditions, n/a rows, the bench's numbers."""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from masenv import scenarios
from masenv.simulator.config import AGENT_KINDS
from train.bench import pipeline, suite_run, suites
from train.bench.bundles import policy_path
from train.bench.settings import BenchConfig
from train.bench.tuning_info import SPECIFICATION
from train.cli import main

NAMES = (
    "multisine",
    "sin0.25",
    "sin1.0",
    "ramp",
    "steps",
    "noise",
    "comm-delay",
    "backlash-mismatch",
    "large-20",
    "random-8",
)


def test_heldout_conditions_are_documented_transforms() -> None:
    assert tuple(c.name for c in suites.HELDOUT) == NAMES
    base = scenarios.get("default")
    by_name = {c.name: c.scenario() for c in suites.HELDOUT}
    for name in ("multisine", "sin0.25", "sin1.0", "ramp", "steps"):
        scn = by_name[name]  # only the leader differs from default
        assert scn.leader != base.leader
        assert (scn.agents, scn.graph, scn.sim, scn.comm) == (
            base.agents,
            base.graph,
            base.sim,
            base.comm,
        )
    assert by_name["sin0.25"].leader.freqs[0] == 0.25
    assert by_name["sin1.0"].leader.freqs[0] == 1.0
    assert by_name["multisine"].leader.kind == "multisine"
    assert by_name["steps"].leader.kind == "steps"
    assert by_name["ramp"].leader.kind == "ramp"
    assert by_name["noise"].sim.noise_std == suites.NOISE_STD > 0
    assert by_name["comm-delay"].comm == scenarios.get("comm-delay").comm
    assert by_name["backlash-mismatch"].agents == (
        scenarios.get("backlash-mismatch").agents
    )
    assert by_name["large-20"].size == 20
    assert all(s.name == f"heldout-{n}" for n, s in by_name.items())


def _on_cycle(adj: np.ndarray) -> np.ndarray:
    """Followers that reach themselves along edges k -> j (adj[j, k] > 0)."""
    step = (adj.T > 0).astype(int)  # step[k, j]: k sends to j
    reach = step.copy()
    for _ in range(len(adj)):
        reach = ((reach + reach @ step) > 0).astype(int)
    return np.diag(reach) > 0


def test_random8_has_a_cycle_through_a_pinned_follower() -> None:
    scn = next(c for c in suites.HELDOUT if c.name == "random-8").scenario()
    adj = np.array(scn.graph.adjacency)
    pinned = np.array(scn.graph.pinning) > 0
    assert scn.size == 8
    assert pinned.sum() == suites.RANDOM8_PINNED
    assert (_on_cycle(adj) & pinned).any()
    assert {a.kind for a in scn.agents} == set(AGENT_KINDS)


def test_random8_seed_is_the_first_that_fits() -> None:
    """RANDOM8_SEED is documented as the first seed with both properties."""
    for seed in range(suites.RANDOM8_SEED + 1):
        scn = scenarios.random_scenario(
            8,
            seed,
            pinned=suites.RANDOM8_PINNED,
            cycles=suites.RANDOM8_CYCLES,
            max_in_degree=suites.RANDOM8_MAX_IN_DEGREE,
        )
        adj = np.array(scn.graph.adjacency)
        pinned = np.array(scn.graph.pinning) > 0
        fits = (_on_cycle(adj) & pinned).any() and {a.kind for a in scn.agents} == set(
            AGENT_KINDS
        )
        assert fits == (seed == suites.RANDOM8_SEED), seed


def test_unknown_suite_and_bad_condition_are_refused() -> None:
    with pytest.raises(ValueError, match="--suite"):
        suites.get_suite("nope")
    with pytest.raises(ValueError, match=r"Condition\.name"):
        suites.Condition("a b", "x", lambda s: s)
    with pytest.raises(ValueError, match=r"Condition\.description"):
        suites.Condition("a", " ", lambda s: s)


def _doc(rms_mm: list[float], tv: list[float], diverged: int) -> dict[str, Any]:
    agents = {f"follower_{j}": f"A{j}" for j in range(len(rms_mm))}
    return {
        "agents": agents,
        "controllers": {
            "row": {
                "diverged": diverged,
                "tuning": {"method": SPECIFICATION},
                "agents": {
                    a: {"rms": {"mean": r * 1e-3}, "u_tv": {"mean": t}}
                    for a, r, t in zip(agents, rms_mm, tv, strict=True)
                },
            }
        },
    }


def test_summary_team_worst_tv_and_end_reasons() -> None:
    doc = _doc([1.0, 4.0, 2.5], [3.0, 6.0, 9.0], diverged=1)
    rec = suite_run.summarize(doc, "row", np.array([False, True, False]))
    assert rec["team_rms"] == pytest.approx(2.5e-3)
    assert rec["worst_agent_rms"] == pytest.approx(4e-3)
    assert rec["worst_agent"] == "A1"
    assert rec["tv"] == pytest.approx(6.0)
    assert rec["diverged"] == 1
    assert rec["end_reasons"] == {"diverged": 1, "horizon": 2}
    assert rec["end_reason_per_seed"] == ["horizon", "diverged", "horizon"]


def test_summary_of_a_row_diverged_on_every_seed() -> None:
    doc = _doc([math.nan, math.nan], [math.nan, math.nan], diverged=2)
    rec = suite_run.summarize(doc, "row", np.array([True, True]))
    assert rec["team_rms"] is None
    assert rec["worst_agent_rms"] is None
    assert rec["end_reasons"] == {"diverged": 2}


class _PickyPolicy:
    """Acts on scenarios of at most five followers (like a fixed input width)."""

    def check(self, scenario: Any) -> None:
        if scenario.size > 5:
            raise ValueError(
                f"scenario {scenario.name!r}: an agent has 6 in-neighbours, the "
                "policy reads at most 4 (max_neighbours)"
            )


def test_a_bundle_that_cannot_act_is_na_not_an_error(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    path = str(policy_path("default", "ars"))
    monkeypatch.setattr(
        suite_run, "_bundles", lambda cfg: {"ars": (path, _PickyPolicy())}
    )
    cfg = suite_run.SuiteConfig(controllers=("pid", "ars"), seeds=(0,), horizon=1.0)
    planned = {pc.condition.name: pc for pc in suite_run.plan_suite(cfg)}
    for name in ("large-20", "random-8"):
        pc = planned[name]
        assert pc.unavailable == {
            "ars": "an agent has 6 in-neighbours, the policy reads at most 4 "
            "(max_neighbours)"
        }
        assert {t.controller for t in pc.tasks} == {"pid"}
    assert {t.controller for t in planned["noise"].tasks} == {"pid", "ars"}
    assert planned["noise"].unavailable == {}


@pytest.fixture(scope="module")
def suite_out(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("suite") / "res"
    argv = ["bench", "--suite", "heldout", "--controllers", "pid", "--seeds", "0,1"]
    argv += ["--horizon", "1", "--no-figures", "--no-progress", "--out", str(out)]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(argv) == 0
    return out, buf.getvalue()


def _strict(text: str) -> Any:
    def refuse(name: str) -> None:
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


def test_suite_writes_strict_json_with_every_condition(
    suite_out: tuple[Path, str],
) -> None:
    out, printed = suite_out
    doc = _strict((out / "results.json").read_text())
    assert [c["name"] for c in doc["conditions"]] == list(NAMES)
    assert doc["rows"] == ["pid"]
    assert doc["tuning"]["pid"]["method"] == SPECIFICATION
    for cond in doc["conditions"]:
        rec = cond["rows"]["pid"]
        assert rec["status"] == "ok"
        assert rec["diverged"] + rec["end_reasons"].get("horizon", 0) == 2
        assert rec["worst_agent_rms"] >= rec["team_rms"] > 0
    table = (out / "results.md").read_text()
    assert printed.startswith(table.split("\n\n")[0])
    for name in NAMES:
        assert f"| {name} | " in table
    assert "| tuning | specification constants, 0 env-s |" in table


@pytest.mark.parametrize("name", ["steps", "comm-delay", "random-8"])
def test_each_condition_is_the_bench_on_its_scenario(
    suite_out: tuple[Path, str], name: str
) -> None:
    """The suite's numbers are exactly a plain bench run on the condition."""
    doc = _strict((suite_out[0] / "results.json").read_text())
    rec = next(c for c in doc["conditions"] if c["name"] == name)["rows"]["pid"]
    cond = next(c for c in suites.HELDOUT if c.name == name)
    ref = pipeline.run(
        BenchConfig(
            scenario=cond.scenario(),
            controllers=("pid",),
            seeds=(0, 1),
            horizon=1.0,
            progress=False,
            figures=False,
        )
    )[0]["controllers"]["pid"]["agents"]
    rms = [ref[a]["rms"]["mean"] for a in ref]
    assert rec["team_rms"] == pytest.approx(float(np.mean(rms)), rel=1e-12)
    assert rec["worst_agent_rms"] == max(rms)
    assert rec["tv"] == pytest.approx(
        float(np.mean([ref[a]["u_tv"]["mean"] for a in ref])), rel=1e-12
    )


@pytest.mark.parametrize(
    ("extra", "option"),
    [
        (["--suite", "nope"], "--suite"),
        (["--suite", "heldout", "--scenario", "comm-delay"], "--scenario"),
        (["--suite", "heldout", "--decompose"], "--decompose"),
    ],
)
def test_suite_option_errors_name_the_option(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], option: str
) -> None:
    out = tmp_path / "res"
    code = main(["bench", *extra, "--controllers", "pid", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert option in err
    assert not out.exists()


def _suite_doc() -> dict[str, Any]:
    ok = {
        "status": "ok",
        "team_rms": 0.01,
        "worst_agent_rms": 0.02,
        "worst_agent": "A1",
        "tv": 5.0,
        "diverged": 1,
        "end_reasons": {"diverged": 1, "horizon": 1},
        "tuning": {"method": SPECIFICATION, "budget_env_s": 0},
    }
    lost = {**ok, "team_rms": math.nan, "worst_agent_rms": None, "tv": None}
    lost["diverged"] = 2
    na = {"status": "n/a", "reason": "an agent has 6 in-neighbours"}
    conds = [
        {"name": "a", "description": "first", "rows": {"pid": ok, "ars": na}},
        {"name": "b", "description": "second", "rows": {"pid": lost, "ars": na}},
    ]
    return {
        "suite": "heldout",
        "trained_on": "default",
        "rows": ["pid", "ars"],
        "seeds": [0, 1],
        "horizon": 40.0,
        "window": [20.0, 40.0],
        "tuning": {"pid": ok["tuning"], "ars": {"method": "ARS", "cpu_s": 3.0}},
        "conditions": conds,
        "command": "masenv bench --suite heldout",
    }


def test_cells_show_divergences_and_na_reasons() -> None:
    from train.bench.suite_report import markdown

    table = markdown(_suite_doc())
    assert "| a | 10.0 / 20.0, TV 5.0, **diverged 1/2** | n/a: an agent has 6" in table
    assert "| b | diverged 2/2 | n/a: an agent has 6 in-neighbours |" in table
    assert "| tuning | specification constants, 0 env-s | ARS, 3 CPU-s |" in table
    assert "seeds 0-1, 40 s, window [20, 40] s" in table


def test_suite_outputs_are_written_atomically_with_the_figure(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from train.bench.suite_report import FIGURE, write

    out = write(_suite_doc(), tmp_path / "res")
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted([FIGURE, "masenv-run.json", "results.json", "results.md"])
    doc = _strict((out / "results.json").read_text())
    assert doc["conditions"][1]["rows"]["pid"]["team_rms"] is None  # nan -> null
    assert doc["run_id"]


def test_tuned_rows_run_their_tuned_values_on_every_condition(
    monkeypatch, tmp_path: Path
) -> None:
    """Regression: the suite ran ``atcbaic-tuned`` and ``pid-ff`` with their
    specification constants (atcbaic-tuned equal to atcbaic on every condition);
    each condition's bench now carries the values shipped for ``default``."""
    from train.bench import suite_command
    from train.bench.tuning import tuned_options

    seen: dict[str, Any] = {}

    def capture(cfg: suite_run.SuiteConfig) -> dict[str, Any]:
        seen["cfg"] = cfg
        raise SystemExit(0)

    monkeypatch.setattr(suite_command, "run_suite", capture)
    rows = ("atcbaic", "atcbaic-tuned", "pid-ff")
    argv = ["bench", "--suite", "heldout", "--controllers", ",".join(rows)]
    with pytest.raises(SystemExit):
        main([*argv, "--out", str(tmp_path / "out")])
    cfg = seen["cfg"]
    paths, opts = tuned_options(rows, "default", {})
    assert set(paths) == {"atcbaic-tuned", "pid-ff"}
    assert dict(cfg.tuned) == paths
    planned = suite_run.plan_suite(cfg)
    assert [pc.condition.name for pc in planned] == list(NAMES)
    for pc in planned:
        assert pc.bench is not None
        assert dict(pc.bench.tuned) == paths
        for row in paths:
            assert pc.bench.controller_options[row] == opts[row]
        assert "atcbaic" not in pc.bench.controller_options
