"""Learned rows of the backlash study: row mapping and the gain split's arithmetic."""

from __future__ import annotations

import dataclasses

import pytest

from agents import LearnedPolicy
from agents.residual import ResidualConfig
from masenv import scenarios
from train.bench import backlash_eval, bundles


def test_learned_row_follows_the_bundles_base_controller():
    pol = LearnedPolicy.load(str(bundles.policy_path("default", "ppo-residual")))
    assert bundles.learned_row(pol) == "ppo-residual"
    pol.residual = dataclasses.replace(
        pol.residual, base_options={"backlash_compensation": False}
    )
    assert bundles.learned_row(pol) == "ppo-residual-nocomp"
    pol.residual = ResidualConfig(base_options={"backlash_compensation": True})
    assert bundles.learned_row(pol) == "ppo-residual"


def test_gain_split_arithmetic(monkeypatch):
    """Known answer: gain 10 mm, of which 2 mm also without backlash -> 80 %."""
    calls = []

    def fake_row(scn, what, seeds, horizon, window, x0_std=0.05):
        calls.append((scn, what))
        assert {a.actuator.kind for a in scn.agents} == {"none"}  # the ideal plant
        return {"team_rms": 0.020 if isinstance(what, str) else 0.018}

    monkeypatch.setattr(backlash_eval, "row", fake_row)
    true_rows = {
        "atcbaic-nocomp": {"team_rms": 0.060},
        "ppo-residual-nocomp": {"team_rms": 0.050},
    }
    scn = scenarios.get("backlash-unknown")
    split = backlash_eval.gain_split(
        scn, "ppo-residual-nocomp", object(), true_rows, (100,), 40.0, (20.0, 40.0)
    )
    assert calls[0][1] == "atcbaic-nocomp"
    assert split["gain"] == pytest.approx(0.010)
    assert split["gain_ideal"] == pytest.approx(0.002)
    assert split["backlash_share_of_gain"] == pytest.approx(0.8)


@pytest.mark.parametrize(
    ("scenario", "row"),
    [
        ("backlash-unknown", "ppo-residual-nocomp"),
        ("backlash-wide-drift", "ppo-residual"),
    ],
)
def test_shipped_backlash_models_load_as_their_rows(scenario, row):
    assert row in bundles.available_learned(scenario)
    path = bundles.policy_path(scenario, row)
    pol, _ = bundles.load_checked(path)
    assert bundles.learned_row(pol) == row
    assert (path / "PROVENANCE.md").exists()
    size = sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    assert size < 5 * 2**20
