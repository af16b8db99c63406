"""Install a finished training run as a shipped model, atomically.

The model directory is staged next to its target and swapped in with one rename
(:class:`train.common.outputs.RunDirectory`): a failed or interrupted install
leaves the shipped model as it was. What is copied depends on the entry's
install kind (:mod:`train.ship.manifest`); every install writes a
``PROVENANCE.md`` generated from the run's own records (command, commit,
machine, budget, selection), so no figure in it is typed by hand.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from train.common.outputs import RunDirectory
from train.ship.manifest import BUNDLE_FILES, RUN_EXTRAS, ShippedModel

__all__ = ["check_run", "install", "provenance_text"]

#: Validation history of ``ars`` and ``tuned`` runs, renamed in the model.
HISTORY = ("history.json", "validation_history.json")
#: Appended to the PROVENANCE of a ``--smoke`` install.
SMOKE_WARNING = (
    "\n**Smoke run**: a budget of seconds that checks the pipeline; not a model to "
    "use (the selection above describes the full command's).\n"
)


def _bundle_file(entry: ShippedModel) -> str:
    return "tuned.json" if entry.install == "tuned" else "policy.json"


def check_run(entry: ShippedModel, run: Path, smoke: bool = False) -> Path:
    """The run's bundle directory, checked before anything is copied.

    Raises
    ------
    ValueError
        ``run: ...`` when the run directory or its bundle is missing.
    """
    bundle = run / entry.bundle_in(smoke)
    want = bundle / _bundle_file(entry)
    if not want.is_file():
        raise ValueError(f"run: {entry.path}: no {want} (did the command finish?)")
    if entry.install != "run" and not (run / HISTORY[0]).is_file():
        raise ValueError(f"run: {entry.path}: no {run / HISTORY[0]}")
    return bundle


def _copy(src: Path, dst: Path) -> None:
    if src.is_dir():
        shutil.copytree(src, dst)
    else:
        shutil.copy2(src, dst)


def _ars_record(
    entry: ShippedModel, meta: Mapping[str, Any], run: Path
) -> dict[str, Any]:
    """The tuning record of an ARS checkpoint (what ``masenv bench`` prints)."""
    cfg = json.loads((run / "result.json").read_text())["config"]
    val = meta["info"]["validation"]
    period_s = (
        float(meta["period"]) * 0.002 if "period_s" not in meta else meta["period_s"]
    )
    n_agents = len(val["rms_mm"])
    scales = ", ".join(f"{k} / {v:g}" for k, v in cfg.get("feature_scales", []))
    kinds = " / ".join(f"{k} {w:g}" for k, w in cfg.get("tv_weight_by_kind", []))
    method = (
        f"ARS ({cfg['directions']} directions, top {cfg['top']}, exploration "
        f"{cfg['noise']:g}, step {cfg['step']:g}, {cfg['seeds_per_direction']} seed(s) "
        f"per direction"
        + (f", inputs {scales}" if scales else "")
        + (f", cost TV weight {kinds}" if kinds else "")
        + ")"
        + (f", {entry.selection}" if entry.selection else "")
    )
    record: dict[str, Any] = {
        "method": method,
        "budget_env_s": round(val["env_steps"] * period_s, 6),
        "budget_agent_steps": int(val["env_steps"]) * n_agents,
        "cpu_s": round(float(val["cpu_s"]), 1),
        "selection_seeds": list(cfg["val_seeds"]),
    }
    record.update(dict(entry.prior_cost))
    return record


def install(
    entry: ShippedModel,
    run: Path,
    models_root: Path,
    command: str = "",
    smoke: bool = False,
) -> Path:
    """Copy ``run`` into ``models_root / entry.path``; return the new directory.

    Parameters
    ----------
    entry : ShippedModel
        What to install.
    run : Path
        The run directory its command wrote.
    models_root : Path
        The ``models/`` directory.
    command : str
        The command line that made the run (recorded in the manifest).
    smoke : bool
        The run is a smoke run (its bundle is ``entry.smoke_bundle``).
    """
    bundle = check_run(entry, run, smoke)
    target = models_root / entry.path
    with RunDirectory(target, "model", command=command, adopt=BUNDLE_FILES) as rd:
        for item in sorted(bundle.iterdir()):
            if entry.install == "tuned" and item.name != "tuned.json":
                continue
            _copy(item, rd.path / item.name)
        if entry.install in ("run", "batched"):
            for name in RUN_EXTRAS:
                if (run / name).exists():
                    _copy(run / name, rd.path / name)
        if entry.install != "run":
            shutil.copy2(run / HISTORY[0], rd.path / HISTORY[1])
        if entry.install == "ars":
            meta = json.loads((rd.path / "policy.json").read_text())
            meta["tuning"] = _ars_record(entry, meta, run)
            (rd.path / "policy.json").write_text(
                json.dumps(meta, indent=1, allow_nan=False) + "\n"
            )
        text = provenance_text(entry, rd.path, command)
        if smoke:
            text += SMOKE_WARNING
        (rd.path / "PROVENANCE.md").write_text(text)
        return rd.commit()


def _run_facts(entry: ShippedModel, model: Path) -> tuple[dict[str, Any], list[str]]:
    """The provenance record and the budget lines of an installed model."""
    if entry.install == "tuned":
        doc = json.loads((model / "tuned.json").read_text())
        t = doc["tuning"]
        sel = doc["selected"]
        lines = [
            f"- method: {t['method']}",
            f"- budget: {t['budget_env_s']:,.0f} simulated env-s = "
            f"{t['budget_agent_steps']:,} agent-steps, {t['cpu_s']:.0f} CPU-s",
            f"- selected: iteration {sel['iteration']} (best validation cost "
            f"{sel['cost']:.3f} on seeds {t['selection_seeds']})",
            "- values: " + ", ".join(f"{k}={v:.4g}" for k, v in doc["values"].items()),
        ]
        return doc["provenance"], lines
    meta = json.loads((model / "policy.json").read_text())
    if entry.install == "ars":
        t = meta["tuning"]
        val = meta["info"]["validation"]
        lines = [
            f"- method: {t['method']}",
            f"- budget: {t['budget_env_s']:,.0f} simulated env-s = "
            f"{t['budget_agent_steps']:,} agent-steps to this checkpoint, "
            f"{t['cpu_s']:.0f} CPU-s",
            f"- checkpoint: iteration {val['iteration']}, validation cost "
            f"{val['cost']:.3f} on seeds {t['selection_seeds']}",
        ]
        lines += [f"- before this command: {k} = {v:g}" for k, v in entry.prior_cost]
        return meta["info"]["provenance"], lines
    prov = json.loads((model / "provenance.json").read_text())
    if entry.install == "batched":
        t = meta["info"]["tuning"]
        lines = [
            f"- method: {t['method']}",
            f"- budget: {t['budget_agent_steps']:,} agent-steps "
            f"({t['budget_env_s']:,.0f} env-s), {t['cpu_s']:.0f} CPU-s",
            f"- selected: the validation at {t['selected_at_agent_steps']:,} "
            f"agent-steps on seeds {t['selection_seeds']}",
        ]
        return prov, lines
    res = json.loads((model / "result.json").read_text())
    lines = [
        f"- budget: {res.get('timesteps', 0):,} agent-steps; "
        f"{res.get('wall_s', float('nan')):.0f} s wall, "
        f"{prov.get('cpu_s', float('nan')):.0f} CPU-s",
        _sb3_selection(res),
    ]
    return prov, lines


def _sb3_selection(res: Mapping[str, Any]) -> str:
    best = res.get("best")
    if not isinstance(best, Mapping):
        return "- selection: the run's last policy"
    rms_mm = 1e3 * float(best.get("rms_mean", float("nan")))
    tv = float(best.get("u_tv_mean", float("nan")))
    rule = res.get("selected", "best")
    return (
        f"- selected ({rule}): the validation checkpoint at "
        f"{best.get('timesteps', 0):,} agent-steps (validation mean RMS {rms_mm:.1f} "
        f"mm, mean TV(u) {tv:.1f})"
    )


def provenance_text(entry: ShippedModel, model: Path, command: str) -> str:
    """``PROVENANCE.md`` of an installed model, from the run's own records."""
    prov, lines = _run_facts(entry, model)
    dirty = prov.get("git_dirty") or []
    state = (
        "clean tree"
        if prov.get("dirty") is False
        else "uncommitted: " + ", ".join(str(x).strip() for x in dirty)
        if dirty
        else "tree state unknown"
    )
    head = [
        f"# models/{entry.path}",
        "",
        f"Made by `masenv models remake --only {entry.path}`, which ran:",
        "",
        "```bash",
        command or str(prov.get("command")),
        "```",
        "",
        f"- commit `{prov.get('git_commit')}` ({state}); {prov.get('machine')}; "
        f"started {prov.get('utc')}",
        *lines,
        "- test seeds 0-4 were not used for training, selection or tuning; the test "
        "numbers are in the `masenv report` tables (README, docs/).",
        "",
    ]
    return "\n".join(head)
