"""The tuning record of a bench row: scripted, a bundle's own key, or derived."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from masenv import scenarios
from train.bench.bundles import MODELS_DIR
from train.bench.tuning_info import (
    NOT_RECORDED,
    SPECIFICATION,
    TUNING_FIELDS,
    bundle_tuning,
    tuning_cell,
    tuning_info,
)


def _bundle(root: Path, meta: dict, result: dict | None = None) -> Path:
    root.mkdir()
    (root / "policy.json").write_text(json.dumps(meta))
    if result is not None:
        (root / "result.json").write_text(json.dumps(result))
    return root


def test_scripted_row_runs_its_specification() -> None:
    rec = tuning_info("atcbaic")
    assert rec == {
        "method": SPECIFICATION,
        "budget_env_s": 0,
        "budget_agent_steps": 0,
        "cpu_s": 0,
        "selection_seeds": [],
    }
    assert tuning_cell(rec) == f"{SPECIFICATION}, 0 env-s"


def test_hand_set_options_have_no_recorded_budget() -> None:
    rec = tuning_info("pid", options=(("kp", 2.0),))
    assert "--set" in rec["method"]
    assert all(rec[k] == NOT_RECORDED for k in TUNING_FIELDS[1:])
    assert tuning_cell(rec).endswith(f"budget {NOT_RECORDED}")


def test_a_bundles_tuning_key_is_taken_as_written(tmp_path: Path) -> None:
    given = {"method": "CMA-ES", "budget_env_s": 1234.5, "selection_seeds": [100]}
    root = _bundle(tmp_path / "b", {"kind": "ars", "tuning": given, "info": {}})
    rec = bundle_tuning(root)
    assert rec["method"] == "CMA-ES"
    assert rec["budget_env_s"] == 1234.5
    assert rec["selection_seeds"] == [100]
    assert rec["budget_agent_steps"] == NOT_RECORDED  # absent: never guessed
    assert rec["cpu_s"] == NOT_RECORDED
    assert "1.23k env-s" in tuning_cell(rec)


def test_a_tuning_key_that_is_not_an_object_is_refused(tmp_path: Path) -> None:
    root = _bundle(tmp_path / "b", {"kind": "ars", "tuning": [1, 2]})
    with pytest.raises(ValueError, match="tuning"):
        bundle_tuning(root, "ars")


def test_linear_bundle_budget_from_its_stored_run(tmp_path: Path) -> None:
    meta = {
        "engine": "linear",
        "kind": "ars",
        "scenario": "default",
        "period": 10,
        "info": {"validation": {"env_steps": 1000, "cpu_s": 2.5}},
        "train_config": {"val_seeds": [100, 101]},
    }
    rec = bundle_tuning(_bundle(tmp_path / "b", meta))
    scn = scenarios.get("default")
    assert rec["budget_env_s"] == pytest.approx(1000 * 10 * scn.sim.dt)
    assert rec["budget_agent_steps"] == 1000 * scn.size
    assert rec["cpu_s"] == 2.5
    assert rec["selection_seeds"] == [100, 101]


def test_step_counting_bundle_budget_without_env_time(tmp_path: Path) -> None:
    meta = {
        "kind": "ppo",
        "info": {"timesteps": 2048, "selected": "best"},
        "train_config": {"kind": "ppo", "eval_seeds": [100, 102]},
    }
    rec = bundle_tuning(_bundle(tmp_path / "b", meta, {"learn_cpu_s": 3.0}))
    assert rec["budget_agent_steps"] == 2048  # SB3 timesteps: one per agent-step
    assert rec["budget_env_s"] == NOT_RECORDED  # no RL period stored
    assert rec["cpu_s"] == 3.0
    assert rec["selection_seeds"] == [100, 102]
    assert rec["method"].startswith("ppo (sb3)")


def test_shipped_ars_budget_matches_its_provenance() -> None:
    """The derived record agrees with the budget its PROVENANCE states."""
    root = MODELS_DIR / "default" / "ars"
    text = (root / "PROVENANCE.md").read_text()
    text = text[text.index("to the selected checkpoint") :]  # the budget's own line
    stated = re.search(r"= ([\d,]+) agent-steps", text)
    cpu = re.search(r"; ([\d.]+) CPU-s", text)
    assert stated
    assert cpu
    rec = bundle_tuning(root)
    assert rec["budget_agent_steps"] == int(stated.group(1).replace(",", ""))
    assert rec["cpu_s"] == pytest.approx(float(cpu.group(1)))


def test_a_tuning_key_under_info_is_found(tmp_path: Path) -> None:
    given = {"method": "optuna TPE", "cpu_s": 99.0}
    root = _bundle(tmp_path / "b", {"kind": "pid-ff", "info": {"tuning": given}})
    rec = bundle_tuning(root)
    assert rec["method"] == "optuna TPE"
    assert rec["cpu_s"] == 99.0
    assert rec["budget_env_s"] == NOT_RECORDED
