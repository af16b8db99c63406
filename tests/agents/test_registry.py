"""The learner registry: one line makes a kind known to train, bench and the loader."""

from __future__ import annotations

import ast
import importlib.util
import json
import sys
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents import registry
from agents.bundle import BUNDLE_META, BUNDLE_VERSION
from agents.policies import load_policy
from agents.registry import Learner

ROOT = Path(__file__).resolve().parents[2]
#: The fake learner: its bundle kind, train name, engine and loader module.
FAKE_KIND, FAKE_COMMAND, FAKE_ENGINE = "fake", "fake-train", "fake-engine"
FAKE_LOADER, FAKE_TRAINER = "fake_learner_loader", "fake_learner_trainer"
#: Training defaults of the fake kind, all different from every shipped kind's.
FAKE_GAMMA, FAKE_LOG_STD, FAKE_WARMUP, FAKE_SELECT = 0.9, -0.7, 3, "last"


class FakePolicy:
    """Holds a constant command fraction (and zero messages); counts its calls."""

    def __init__(self, command: float) -> None:
        self.kind = FAKE_KIND
        self.scenario = "default"
        self.residual = None
        self.period: int | None = None
        self.command = command
        self.calls = 0
        self.action_dim = 0

    def check(self, scenario: Any) -> None:
        del scenario

    def bind(self, stepper: Any) -> Any:
        self.action_dim = int(stepper.action_dim)
        return types.SimpleNamespace(build=lambda obs: obs)

    def act(self, obs: np.ndarray) -> np.ndarray:
        self.calls += 1
        out = np.zeros((obs.shape[0], obs.shape[1], self.action_dim))
        out[..., 0] = self.command
        return out


def _fake_bundle(root: Path, command: float, engine: str = FAKE_ENGINE) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    meta = {"format": BUNDLE_VERSION, "engine": engine, "kind": FAKE_KIND}
    meta["command"] = command
    (root / BUNDLE_META).write_text(json.dumps(meta))
    return root


@pytest.fixture
def fake_learner(monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    """One registry line (and its loader and trainer modules) for a new kind."""
    seen: dict[str, Any] = {"loaded": [], "trained": []}

    def load_bundle(path: str | Path) -> FakePolicy:
        meta = json.loads((Path(path) / BUNDLE_META).read_text())
        pol = FakePolicy(float(meta["command"]))
        seen["loaded"].append(pol)
        return pol

    def cli(args: Any) -> int:
        seen["trained"].append(args)
        return 0

    loader = types.ModuleType(FAKE_LOADER)
    loader.load_bundle = load_bundle  # type: ignore[attr-defined]
    trainer = types.ModuleType(FAKE_TRAINER)
    trainer.cli = cli  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, FAKE_LOADER, loader)
    monkeypatch.setitem(sys.modules, FAKE_TRAINER, trainer)
    line = Learner(
        kind=FAKE_KIND,
        command=FAKE_COMMAND,
        family="scratch",
        loaders=((FAKE_ENGINE, FAKE_LOADER),),
        gamma=FAKE_GAMMA,
        log_std_init=FAKE_LOG_STD,
        critic_warmup=FAKE_WARMUP,
        select=FAKE_SELECT,
    )
    monkeypatch.setitem(registry.LEARNERS, FAKE_KIND, line)
    from train.learn import command

    monkeypatch.setitem(command.TRAINERS, FAKE_ENGINE, FAKE_TRAINER)
    return seen


# ------------------------------------------------------------------ the shipped
def test_bench_rows_are_every_kind_then_its_variants() -> None:
    from train.bench import bundles

    rows = registry.bench_rows()
    assert tuple(bundles.LEARNED) == rows
    for learner in registry.LEARNERS.values():
        k = rows.index(learner.kind)
        assert rows[k + 1 : k + 1 + len(learner.variants)] == learner.variants
    from train.bench.tuning import TUNED_ROWS
    from train.learn.tune import TUNED_FILE

    shipped = {p.name for p in (ROOT / "models").glob("*/*") if p.is_dir()}
    tuned = {p.parent.name for p in (ROOT / "models").glob(f"*/*/{TUNED_FILE}")}
    assert tuned <= set(TUNED_ROWS)  # shipped tuned values fill a tuned row
    assert shipped - tuned <= set(rows)  # every shipped bundle fills a registered row


def test_every_loader_module_has_load_bundle_and_every_engine_a_trainer() -> None:
    from train.learn.command import TRAINERS

    for learner in registry.LEARNERS.values():
        for _, module in learner.loaders:
            spec = importlib.util.find_spec(module)  # without importing ray/torch
            assert spec is not None, module
            assert spec.origin is not None, module
            tree = ast.parse(Path(spec.origin).read_text())
            names = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
            assert "load_bundle" in names, module
    assert set(registry.engines()) <= set(TRAINERS)


def test_unknown_names_and_bad_entries_are_named_errors() -> None:
    with pytest.raises(ValueError, match=r"unknown policy kind 'td3'"):
        registry.get("td3")
    with pytest.raises(ValueError, match=r"unknown learner 'td3'"):
        registry.by_command("td3")
    good: dict[str, Any] = {
        "kind": "k",
        "command": "c",
        "family": "scratch",
        "loaders": (("e", "m"),),
    }
    Learner(**good)
    for field, value, message in [
        ("family", "supervised", r"Learner\.family"),
        ("loaders", (), r"Learner\.loaders"),
        ("loaders", (("e", "m"), ("e", "n")), r"Learner\.loaders: an engine"),
        ("kind", " k", r"Learner\.kind"),
        ("select", "first", r"Learner\.select"),
        ("gamma", 0.0, r"Learner\.gamma"),
    ]:
        with pytest.raises(ValueError, match=message):
            Learner(**{**good, field: value})
    with pytest.raises(ValueError, match=r"kind 'k' has no 'sb3' bundles"):
        Learner(**good).loader("sb3")


# ---------------------------------------------------------------- a new kind
def test_a_registered_kind_is_a_train_kind_with_its_defaults(fake_learner) -> None:
    from train.cli import main
    from train.learn.config import LEARNER_PRESET, TrainConfig

    cfg = TrainConfig(kind=FAKE_COMMAND).resolved()
    assert cfg.policy_kind == FAKE_KIND
    assert (cfg.ppo.gamma, cfg.ppo.log_std_init) == (FAKE_GAMMA, FAKE_LOG_STD)
    assert cfg.ppo.critic_warmup_rollouts == FAKE_WARMUP
    assert cfg.select == FAKE_SELECT
    assert cfg.env == LEARNER_PRESET  # a scratch kind gets the learner view
    assert main(["train", FAKE_COMMAND, "--scenario", "homogeneous"]) == 0
    (args,) = fake_learner["trained"]  # dispatched to its engine's trainer
    assert (args.kind, args.scenario) == (FAKE_COMMAND, "homogeneous")


def test_without_the_line_train_refuses_the_kind() -> None:
    from train.learn.config import TrainConfig

    with pytest.raises(ValueError, match=r"TrainConfig\.kind: one of"):
        TrainConfig(kind=FAKE_COMMAND)
    assert FAKE_KIND not in registry.BENCH_ROWS


def test_a_registered_kind_is_loaded_and_benched(fake_learner, tmp_path) -> None:
    from train.bench import bundles, execute, planning, settings

    low = _fake_bundle(tmp_path / "low", 0.0)
    high = _fake_bundle(tmp_path / "high", 0.5)
    assert isinstance(load_policy(low), FakePolicy)
    assert FAKE_KIND in bundles.LEARNED
    with pytest.raises(ValueError, match=r"kind 'fake' has no 'sb3' bundles"):
        load_policy(_fake_bundle(tmp_path / "sb3", 0.0, engine="sb3"))
    rms = []
    for bundle in (low, high):
        cfg = settings.BenchConfig(
            controllers=(FAKE_KIND,),
            policies={FAKE_KIND: str(bundle)},
            seeds=(0,),
            horizon=0.2,
            figures=False,
            progress=False,
            out=str(tmp_path / "out"),
        )
        (task,) = planning.plan(cfg)
        assert (task.controller, task.policy) == (FAKE_KIND, str(bundle.resolve()))
        res = execute.run_task(task)
        assert res.controller == FAKE_KIND
        rms.append(res.metrics["rms"])
    pol = fake_learner["loaded"][-1]
    assert pol.calls > 0  # the bench acted with the loaded policy
    assert np.isfinite(rms[0]).all()
    assert np.isfinite(rms[1]).all()
    assert not np.array_equal(rms[0], rms[1])  # and its actions reached the plant
