"""``masenv speed`` with a tiny budget (a smoke test of the harness, not a timing)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from train.cli import main
from train.speed import command as speed
from train.speed import harness as speed_harness
from train.speed import loops as speed_loops
from train.speed import markdown as speed_markdown
from train.speed import registry as speed_registry

#: pettingzoo.test imports a deprecated module shim on first use
OLD_API_WARNING = "ignore:The old environment creation API:DeprecationWarning"
DEFAULT_CASES = ("parallel_env", "mpe2", "batched", "floor")
TINY = ["--repeats", "1", "--seconds", "0.1", "--batch", "32", "--memory-steps", "50"]


@pytest.fixture
def extra_case() -> Iterator[str]:
    def build(settings: speed_registry.BenchSettings) -> speed_registry.Runner:
        raise speed_registry.CaseUnavailable("not on this machine")

    key = "test_unavailable"
    speed_registry.register_case(
        speed_registry.Case(
            key=key, label="(x) unavailable", build=build, default=False
        )
    )
    yield key
    del speed_registry.CASES[key]


def test_speed_cli_reports_all_four_cases(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "speed.json"
    # regression: an existing --json file failed with FileExistsError after the
    # whole run (results lost); it is now replaced atomically at the end
    path.write_text("results of an earlier run")
    assert main(["speed", *TINY, "--json", str(path)]) == 0
    out = capsys.readouterr().out
    result = json.loads(path.read_text())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["speed.json"]  # no temp left
    assert tuple(result["cases"])[: len(DEFAULT_CASES)] == DEFAULT_CASES
    for key, case in result["cases"].items():
        assert case["status"] == "ok", (key, case.get("reason"))
        assert len(case["rates"]) == 1
        assert case["median"] > 0, key
        assert case["steps_per_repeat"] >= 1
        assert case["label"] in out
    assert result["cases"]["batched"]["units_per_step"] == 32
    assert result["cases"]["parallel_env"]["real_time_factor"] > 0
    assert result["cases"]["parallel_env"]["ratio_vs_mpe2"] > 0
    assert result["calibration"]["ms_median"] > 0
    mem = result["memory"]
    assert mem["steps"] == 50
    assert mem["tracemalloc_peak_kib"]["10x"] > 0
    targets = {t["key"]: t for t in result["targets"]}
    core_targets = ["parallel_env_rate", "parallel_env_vs_mpe2", "batched_rate"]
    assert [k for k in targets if k in core_targets] == core_targets
    assert list(targets)[-1] == "memory_flat"
    for key in [*core_targets, "memory_flat"]:
        assert isinstance(targets[key]["passed"], bool)
        assert ("PASS" if targets[key]["passed"] else "MISS") in out
    assert "| case | env-steps/s (median) |" in out


def test_skipped_case_and_selection(extra_case: str) -> None:
    settings = speed_registry.BenchSettings(
        repeats=2, seconds=0.05, memory_steps=0, cases=("floor", extra_case)
    )
    result = speed.run_speed(settings)
    assert list(result["cases"]) == ["floor", extra_case]
    assert result["cases"][extra_case] == {
        "label": "(x) unavailable",
        "status": "skipped",
        "reason": "not on this machine",
    }
    floor = result["cases"]["floor"]
    assert len(floor["rates"]) == 2
    # The summary statistics are those of the recorded rates (computed here
    # independently), not merely ordered.
    rates = np.asarray(floor["rates"], dtype=float)
    assert floor["min"] == pytest.approx(rates.min())
    assert floor["median"] == pytest.approx(float(np.median(rates)))
    assert floor["max"] == pytest.approx(rates.max())
    assert floor["spread"] == pytest.approx(
        (rates.max() - rates.min()) / np.median(rates)
    )
    assert result["memory"] is None
    by_key = {t["key"]: t for t in result["targets"]}
    assert by_key["parallel_env_rate"]["passed"] is None
    text = speed_markdown.format_markdown(result)
    assert "skipped: not on this machine" in text
    assert "n/a" in text


def test_unknown_case_and_bad_settings_are_errors(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["speed", "--cases", "nope"]) == 2
    assert "unknown benchmark case(s) ['nope']" in capsys.readouterr().err
    with pytest.raises(ValueError, match="repeats"):
        speed_registry.BenchSettings(repeats=0)
    with pytest.raises(ValueError, match="already registered"):
        speed_registry.register_case(speed_registry.CASES["floor"])


@pytest.mark.filterwarnings(OLD_API_WARNING)
def test_floor_env_passes_the_parallel_api_test() -> None:
    from pettingzoo.test import parallel_api_test

    from masenv import scenarios

    parallel_api_test(speed_loops.FloorEnv(scenarios.get("default")), num_cycles=20)


def test_vmas_cases_report_not_installed_without_vmas(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Without the peers extra the VMAS rows are skipped, and the ratio is n/a."""
    import sys

    monkeypatch.setitem(sys.modules, "vmas", None)  # import vmas -> ImportError
    settings = speed_registry.BenchSettings(
        repeats=1,
        seconds=0.05,
        batch=8,
        memory_steps=0,
        cases=("batched", "vmas", "vmas_threads"),
    )
    result = speed.run_speed(settings)
    for key in ("vmas", "vmas_threads"):
        case = result["cases"][key]
        assert case["status"] == "skipped"
        assert "vmas is not installed" in case["reason"]
    assert result["cases"]["batched"]["ns_per_agent_substep"] > 0
    by_key = {t["key"]: t for t in result["targets"]}
    assert by_key["batched_vs_vmas"]["value"] is None
    assert by_key["batched_vs_vmas"]["passed"] is None
    assert "skipped: vmas is not installed" in speed_markdown.format_markdown(result)


def test_vmas_ratio_is_the_per_round_median() -> None:
    """(3)/(V) is computed round by round (same machine state), then the median."""
    result = {
        "cases": {
            "batched": {"status": "ok", "rates": [300.0, 100.0, 250.0]},
            "vmas": {"status": "ok", "rates": [100.0, 100.0, 100.0]},
        }
    }
    assert speed_registry.TARGETS["batched_vs_vmas"].value(result) == 2.5


def test_memory_check_measures_steps_not_resets() -> None:
    """Regression: random actions diverged the open loop within the 10 L run and the
    resets' transient buffers (+149 KiB) were reported as growth with episode length.
    Both runs now step inside one episode, so what is compared is the steps alone."""
    mem = speed_harness.measure_memory(steps=200)
    assert mem["episodes_reset"] == 0
    assert mem["flat"]
    assert mem["tracemalloc_growth_kib"] < speed_registry.MEMORY_FLAT_BYTES / 1024


def test_speed_out_directory_holds_what_was_printed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--out DIR`` (what ``masenv report`` stores for a speed block): the
    printed tables as results.md, the results as JSON, one committed directory."""
    out = tmp_path / "speed"
    args = ["speed", "--repeats", "1", "--seconds", "0.05", "--memory-steps", "0"]
    assert main([*args, "--cases", "floor", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    text = (out / "results.md").read_text()
    assert text.strip() in printed
    assert "| case | env-steps/s (median) |" in text
    assert list(json.loads((out / "results.json").read_text())["cases"]) == ["floor"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    # the manifest records the command, not where it wrote (no machine path)
    manifest = json.loads((out / "masenv-run.json").read_text())
    assert manifest["command"] == (
        "masenv speed --repeats 1 --seconds 0.05 --batch 1024 --scenario default "
        "--memory-steps 0 --cases floor"
    )
    assert str(tmp_path) not in (out / "masenv-run.json").read_text()


def test_speed_out_is_checked_before_the_run(tmp_path: Path) -> None:
    taken = tmp_path / "taken"
    taken.write_text("a file, not a run directory")
    assert main(["speed", "--cases", "floor", "--out", str(taken)]) == 2
    assert taken.read_text() == "a file, not a run directory"
