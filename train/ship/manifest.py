"""Every shipped model and the one command that re-makes it.

A :class:`ShippedModel` names a directory under ``models/`` (``SCENARIO/ROW``), the
``masenv`` command that trains it (without ``--out``), where the selected bundle
sits in that command's run directory, and what else of the run is kept beside it.
``masenv models remake`` runs the commands and installs the results
(:mod:`train.ship.install`); ``masenv models check`` (and the test suite) fails
when a directory of ``models/`` is not listed here, or an entry has no directory.

Install kinds
-------------
``run``
    A learner run of ``masenv train`` (SB3 or the batched engine): the bundle is
    the run's ``policy/`` (the checkpoint the run selected on its validation seeds).
``batched``
    A run of the batched trainer (``masenv train ppo``, torch engine): the bundle is
    ``best/`` (it carries its tuning record and command), kept with the run's
    ``result.json``, ``provenance.json`` and validation history.
``ars``
    A ``masenv train ars`` run: the bundle is one checkpoint; its ``policy.json``
    gains the tuning record the benchmark prints (method, budget, selection).
``tuned``
    A ``masenv tune`` run: ``tuned.json`` (the selected constants with their record).
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass, field
from pathlib import Path

__all__ = [
    "INSTALL_KINDS",
    "MODELS_DIR",
    "SHIPPED",
    "ShippedModel",
    "by_path",
    "listed_dirs",
    "model_dirs",
]

#: Where the shipped models live, relative to the repository root.
MODELS_DIR = Path("models")
#: How a run becomes a shipped directory (see the module docstring).
INSTALL_KINDS: tuple[str, ...] = ("run", "batched", "ars", "tuned")
#: Files whose presence makes a directory of ``models/`` a shipped model.
BUNDLE_FILES: tuple[str, ...] = ("policy.json", "tuned.json")
#: Run files kept beside the bundle of a ``run`` install.
RUN_EXTRAS: tuple[str, ...] = (
    "config.json",
    "eval.csv",
    "result.json",
    "provenance.json",
    "logs",
)


@dataclass(frozen=True)
class ShippedModel:
    """One directory of ``models/`` and how it is made.

    Parameters
    ----------
    path : str
        ``SCENARIO/ROW`` under :data:`MODELS_DIR`.
    line : str
        The ``masenv`` command that trains it, without ``masenv`` and ``--out``,
        as typed in a POSIX shell (split with :func:`shlex.split`).
    install : str
        One of :data:`INSTALL_KINDS`.
    bundle : str
        The selected bundle's directory inside the run directory (``.`` for
        ``tuned``).
    smoke_line : str
        Extra arguments that shrink the budget to seconds (``masenv models
        remake --smoke``: checks the pipeline, ships nothing meant to be used).
    smoke_bundle : str
        The bundle directory of a smoke run (default: ``bundle``).
    selection : str
        How the shipped checkpoint was chosen, in words, when the run's own
        selection was overridden (printed in the tuning record and PROVENANCE).
    prior_cost : tuple of (str, float)
        Tuning cost spent before this command (a hyper-parameter search that
        chose its settings), stated in the record so the budget is not understated.
    recorded_differs : str
        Why the command that made the directory now in ``models/`` (its recorded
        provenance) differs from :attr:`line`; empty when they agree, which
        ``masenv models check`` verifies.
    """

    path: str
    line: str
    install: str
    bundle: str = "policy"
    smoke_line: str = ""
    smoke_bundle: str = ""
    selection: str = ""
    prior_cost: tuple[tuple[str, float], ...] = field(default=())
    recorded_differs: str = ""

    def __post_init__(self) -> None:
        parts = self.path.split("/")
        if len(parts) != 2 or not all(parts) or any(p in (".", "..") for p in parts):
            raise ValueError(f"ShippedModel.path: SCENARIO/ROW, got {self.path!r}")
        if self.install not in INSTALL_KINDS:
            raise ValueError(
                f"ShippedModel.install: one of {INSTALL_KINDS}, got {self.install!r}"
            )
        argv = self.argv  # a line shlex cannot split raises ValueError here
        if not argv or argv[0] not in ("train", "tune"):
            raise ValueError(f"ShippedModel.line: a train/tune command: {self.line!r}")
        if "--out" in argv or "--out" in self.smoke:
            raise ValueError("ShippedModel.line: --out is set by masenv models")
        for name in ("bundle", "smoke_bundle"):
            rel = Path(getattr(self, name))
            if rel.is_absolute() or ".." in rel.parts:
                raise ValueError(f"ShippedModel.{name}: a path inside the run: {rel}")

    @property
    def argv(self) -> tuple[str, ...]:
        """:attr:`line` split into arguments."""
        return tuple(shlex.split(self.line))

    @property
    def smoke(self) -> tuple[str, ...]:
        """:attr:`smoke_line` split into arguments."""
        return tuple(shlex.split(self.smoke_line))

    def bundle_in(self, smoke: bool = False) -> str:
        """The bundle directory inside a (smoke) run."""
        return (self.smoke_bundle or self.bundle) if smoke else self.bundle

    @property
    def row(self) -> str:
        """The bench row (the directory's last part)."""
        return self.path.split("/")[1]

    @property
    def slug(self) -> str:
        """A file-name-safe form of :attr:`path`."""
        return self.path.replace("/", "--")

    def command(self, out: str | Path, smoke: bool = False) -> tuple[str, ...]:
        """The full ``masenv`` argv (without the program) writing to ``out``."""
        extra = self.smoke if smoke else ()
        return (*self.argv, *extra, "--out", str(out))


_PPO_V1 = (
    " --no-progress --set ppo.log_std_init=-1.0 --set ppo.learning_rate=1e-3"
    " --set ppo.gamma=0.97 --set env.xi_weight=1.0 --set env.reward_scale=0.1"
    ' --set env.actuator_inverse=true --set \'policy_entries=["u_prev",'
    '"leader_weight","yd_ref","kind","xi","xi_rate","y_rate","nb_rate"]\''
    " --set eval_freq=102400"
    " --horizon 5"
)
_RESIDUAL_GAP = (
    " --set residual.filter_tau=0.0 --set residual.lambda_tv=2.0"
    " --set residual.beta=8.0 --no-progress --seed 0 --n-envs 8 --timesteps 2500000"
)
#: The v1 commands wrote Python booleans, which the ``--set`` grammar now refuses.
_V1_BOOLEANS = (
    "recorded with True/False, which --set now refuses (true/false), and before "
    "`train ppo` ran the batched trainer by default (--engine sb3): same run"
)
_BATCHED_SMOKE = (
    "--timesteps 2560 --n-envs 4 --set n_steps=128 --set eval_seconds=2"
    " --set eval_every=1"
)
_SB3_SMOKE = "--timesteps 2048 --set eval_freq=1024 --horizon 2"
#: A residual engages at 10 s, so its smoke episodes run longer.
_RESIDUAL_SMOKE = "--timesteps 2048 --set eval_freq=1024 --horizon 11"
_TUNE = (
    " --seed 0 --set budget_env_s=195100"
    ' --set \'tv_weight_by_kind=[["ugv",0.05],["wmr",0.3],["quad",2.0]]\''
)
#: The per-agent inverse search of ``masenv tune inverse`` (both backlash rows):
#: 40 s episodes scored over seconds 20-40 as the bench scores them, and the
#: checkpoint of the lowest validation RMS within 1.4x the reference row's TV(u).
_INVERSE = (
    " --set budget_env_s=195100 --set noise=0.3 --set step=0.3 --set decay=0.98"
    " --set per_agent=true --set tv_weight=1.0"
    " --set 'tv_weight_by_kind=[[\"wmr\",2.0]]'"
    " --set horizon=40 --set cost_window=20 --set select_tv_ratio=1.4"
)
_TUNE_SMOKE = (
    "--set budget_env_s=300 --set directions=2 --set top=2"
    " --set seeds_per_direction=1 --no-progress"
)
#: The inverse rows' 40 s episodes do not fit the smoke budget: 4 s ones do.
_INVERSE_SMOKE = _TUNE_SMOKE + " --set horizon=4 --set cost_window=2"

#: Every shipped model, in the order ``masenv models remake`` makes them.
SHIPPED: tuple[ShippedModel, ...] = (
    ShippedModel(
        "default/ppo",
        "train ppo --seed 0 --set 'select_reference=[[0.00261,6.63],[0.01457,11.17],"
        "[0.02473,24.91],[0.02052,2.99],[0.01948,5.19]]'",
        "batched",
        bundle="best",
        smoke_line=_BATCHED_SMOKE,
        recorded_differs="trained before the batched command recorded its run "
        "directory; the same trainer, recipe and seed",
    ),
    ShippedModel(
        "default/ppo-residual",
        "train residual --scenario default --timesteps 1500000 --seed 0 --n-envs 8"
        " --no-progress",
        "run",
        smoke_line=_RESIDUAL_SMOKE,
    ),
    ShippedModel(
        "default/ars",
        "train ars --seed 0 --set normalize=false --set seeds_per_direction=1"
        ' --set iterations=300 --set \'feature_scales=[["xi",0.1],["xi_int",0.1]]\''
        ' --set \'tv_weight_by_kind=[["ugv",0.05],["wmr",0.3],["quad",2.0]]\'',
        "ars",
        bundle="checkpoints/iter_00300",
        smoke_line="--set iterations=2 --set eval_every=1 --no-progress",
        smoke_bundle="checkpoints/iter_00002",
        selection="checkpoint 300 chosen on validation seeds by the target ratios "
        "(the best validation cost was iteration 340 of a 400-iteration run)",
        prior_cost=(("tuning_runs", 5.0), ("tuning_cpu_s_all_runs", 580.9)),
        recorded_differs="the shipped checkpoint 300 was taken from a 400-iteration "
        "run; checkpoints do not depend on the total (training seeds 1000 + "
        "iteration), and the 300-iteration run reproduces it bit for bit",
    ),
    ShippedModel(
        "default/atcbaic-tuned",
        "tune atcbaic" + _TUNE,
        "tuned",
        bundle=".",
        smoke_line=_TUNE_SMOKE,
    ),
    ShippedModel(
        "default/pid-ff",
        "tune pid-ff" + _TUNE,
        "tuned",
        bundle=".",
        smoke_line=_TUNE_SMOKE,
    ),
    ShippedModel(
        "backlash-unknown/atcbaic-ars-inverse",
        "tune inverse --no-progress --set scenario=backlash-unknown"
        + _INVERSE
        + " --set select_reference=oracle",
        "tuned",
        bundle=".",
        smoke_line=_INVERSE_SMOKE,
    ),
    ShippedModel(
        "backlash-asym/atcbaic-ars-inverse",
        "tune inverse --no-progress --set scenario=backlash-asym"
        + _INVERSE
        + " --set select_reference=designer",
        "tuned",
        bundle=".",
        smoke_line=_INVERSE_SMOKE,
    ),
    ShippedModel(
        "backlash-mismatch/ppo",
        "train ppo --engine sb3 --scenario backlash-mismatch --timesteps 2000000"
        " --seed 7" + _PPO_V1,
        "run",
        smoke_line=_SB3_SMOKE,
        recorded_differs=_V1_BOOLEANS,
    ),
    ShippedModel(
        "backlash-mismatch/ppo-residual",
        "train residual --scenario backlash-mismatch --timesteps 1500000 --seed 0"
        " --n-envs 8 --set select_tv_ratio=1.4 --no-progress",
        "run",
        smoke_line=_RESIDUAL_SMOKE,
    ),
    ShippedModel(
        "backlash-unknown/ppo-residual-nocomp",
        "train residual --scenario backlash-unknown"
        " --set 'residual.base_options={\"backlash_compensation\": false}'"
        + _RESIDUAL_GAP,
        "run",
        smoke_line=_RESIDUAL_SMOKE,
        recorded_differs=_V1_BOOLEANS,
    ),
    ShippedModel(
        "backlash-wide-drift/ppo-residual",
        "train residual --scenario backlash-wide-drift" + _RESIDUAL_GAP,
        "run",
        smoke_line=_RESIDUAL_SMOKE,
    ),
)


def by_path(path: str) -> ShippedModel:
    """The entry of ``SCENARIO/ROW``.

    Raises
    ------
    ValueError
        ``--only: ...`` naming an unknown model (with the known ones).
    """
    for entry in SHIPPED:
        if entry.path == path:
            return entry
    known = ", ".join(e.path for e in SHIPPED)
    raise ValueError(f"--only: no shipped model {path!r}; known: {known}")


def model_dirs(models_root: Path) -> list[str]:
    """``SCENARIO/ROW`` of every directory of ``models_root`` that holds a bundle."""
    if not models_root.is_dir():
        return []
    return sorted(
        f"{d.parent.name}/{d.name}"
        for d in models_root.glob("*/*")
        if d.is_dir() and any((d / f).is_file() for f in BUNDLE_FILES)
    )


def listed_dirs() -> list[str]:
    """``SCENARIO/ROW`` of every entry of :data:`SHIPPED`."""
    return sorted(e.path for e in SHIPPED)
