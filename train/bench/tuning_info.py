"""The tuning budget of a benchmark row: how its constants or weights were chosen.

Every row of a benchmark (and of a suite) carries one record::

    {"method": ..., "budget_env_s": ..., "budget_agent_steps": ...,
     "cpu_s": ..., "selection_seeds": [...]}

* a scripted row runs its specification constants: method ``"specification
  constants"`` and a budget of 0 (with ``--set`` overrides the values were chosen
  by hand, at an effort nobody recorded);
* a learned row reads its bundle: the metadata key ``tuning`` of ``policy.json``
  (top level, or under ``info``) when the trainer wrote one (its fields are taken
  as they are), else the record
  is derived from what the bundle stores about its training run (the simulated
  env-steps, agent-steps and CPU time to the selected checkpoint, the validation
  seeds). A quantity the bundle does not store is :data:`NOT_RECORDED`, never
  guessed.

``budget_env_s`` is simulated environment time (s, summed over the batch's
environments), ``budget_agent_steps`` the decisions of all agents (one env-step
of N agents is N agent-steps), ``cpu_s`` the training process's CPU time.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from agents.bundle import read_metadata
from masenv import scenarios

__all__ = [
    "NOT_RECORDED",
    "SPECIFICATION",
    "TUNING_FIELDS",
    "bundle_tuning",
    "tuning_cell",
    "tuning_info",
]

#: Value of a budget field a bundle does not store.
NOT_RECORDED = "not recorded"
#: Method of a row that runs its specification constants.
SPECIFICATION = "specification constants"
#: Fields of a tuning record, in this order.
TUNING_FIELDS = (
    "method",
    "budget_env_s",
    "budget_agent_steps",
    "cpu_s",
    "selection_seeds",
)
#: Run summary an SB3 trainer writes next to the bundle (its CPU time).
_RESULT_FILE = "result.json"


def _record(**fields: Any) -> dict[str, Any]:
    """A tuning record with every field (absent ones :data:`NOT_RECORDED`)."""
    return {k: fields.get(k, NOT_RECORDED) for k in TUNING_FIELDS}


def tuning_info(
    row: str, bundle: str | Path | None = None, options: Sequence[Any] = ()
) -> dict[str, Any]:
    """The tuning record of bench row ``row``.

    Parameters
    ----------
    row : str
        Row name (for the messages).
    bundle : str or path, optional
        Policy bundle of a learned row (None for a scripted row).
    options : sequence, optional
        The row's ``--set`` overrides (a scripted row only).

    Returns
    -------
    dict
        The fields of :data:`TUNING_FIELDS`.

    Raises
    ------
    ValueError
        If the bundle's ``tuning`` key is not a JSON object.
    """
    if bundle is not None:
        return bundle_tuning(bundle, row)
    if options:
        return _record(method="specification constants with --set overrides")
    return _record(
        method=SPECIFICATION,
        budget_env_s=0,
        budget_agent_steps=0,
        cpu_s=0,
        selection_seeds=[],
    )


def bundle_tuning(bundle: str | Path, row: str = "") -> dict[str, Any]:
    """The tuning record of a policy bundle (see the module docstring)."""
    root, meta = read_metadata(bundle)
    info = _section(meta, "info")
    train = _section(meta, "train_config")
    if "tuning" in meta or "tuning" in info:
        given = meta["tuning"] if "tuning" in meta else info["tuning"]
        if not isinstance(given, Mapping):
            raise ValueError(
                f"{root}: policy.json 'tuning' of row {row!r} must be a JSON object"
            )
        return _record(**{k: given[k] for k in TUNING_FIELDS if k in given})
    engine = str(meta.get("engine", "sb3"))
    if engine == "linear":
        return _linear(meta, info, train)
    return _steps_run(root, engine, info, train)


def _section(meta: Mapping[str, Any], key: str) -> Mapping[str, Any]:
    """``meta[key]`` if it is a JSON object, else an empty one."""
    value = meta.get(key)
    return value if isinstance(value, Mapping) else {}


def _dt(meta: Mapping[str, Any]) -> float | None:
    """Plant step (s) of the registered scenario a bundle was trained on."""
    name = meta.get("scenario")
    if not isinstance(name, str) or name not in scenarios.names():
        return None
    return float(scenarios.get(name).sim.dt)


def _size(meta: Mapping[str, Any]) -> int | None:
    name = meta.get("scenario")
    if not isinstance(name, str) or name not in scenarios.names():
        return None
    return scenarios.get(name).size


def _linear(
    meta: Mapping[str, Any], info: Mapping[str, Any], train: Mapping[str, Any]
) -> dict[str, Any]:
    """An ARS bundle: env-steps and CPU time to its selected checkpoint."""
    val = _section(info, "validation")
    fields: dict[str, Any] = {"method": "ARS (linear policy), best validation"}
    steps = val.get("env_steps")
    period, dt, size = meta.get("period"), _dt(meta), _size(meta)
    if isinstance(steps, int):
        if isinstance(period, int) and dt is not None:
            fields["budget_env_s"] = round(steps * period * dt, 6)
        if size is not None:
            fields["budget_agent_steps"] = steps * size
    if isinstance(val.get("cpu_s"), (int, float)):
        fields["cpu_s"] = float(val["cpu_s"])
    if isinstance(train.get("val_seeds"), list):
        fields["selection_seeds"] = list(train["val_seeds"])
    return _record(**fields)


def _steps_run(
    root: Path, engine: str, info: Mapping[str, Any], train: Mapping[str, Any]
) -> dict[str, Any]:
    """A bundle of a step-counting trainer (SB3: one sub-env per agent, so its
    timesteps are agent-steps); its RL period is not stored, so no env time."""
    algo = str(train.get("kind", "")) or "learned"
    select = info.get("selected", train.get("select"))
    method = f"{algo} ({engine})"
    if isinstance(select, str):
        method += f", {select} of validations"
    fields: dict[str, Any] = {"method": method}
    if isinstance(info.get("timesteps"), int):
        fields["budget_agent_steps"] = int(info["timesteps"])
    result = root / _RESULT_FILE
    if result.is_file():
        try:
            cpu = json.loads(result.read_text()).get("learn_cpu_s")
        except (OSError, ValueError, AttributeError):
            cpu = None
        if isinstance(cpu, (int, float)):
            fields["cpu_s"] = float(cpu)
    if isinstance(train.get("eval_seeds"), list):
        fields["selection_seeds"] = list(train["eval_seeds"])
    return _record(**fields)


def _amount(value: Any, unit: str) -> str | None:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return None
    for scale, suffix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(value) >= scale:
            return f"{value / scale:.3g}{suffix} {unit}"
    return f"{value:.4g} {unit}"


def tuning_cell(record: Mapping[str, Any]) -> str:
    """The table cell of a tuning record: method and budget.

    Examples
    --------
    >>> tuning_cell(tuning_info("pid"))
    'specification constants, 0 env-s'
    """
    method = str(record.get("method", NOT_RECORDED))
    parts = [
        _amount(record.get("budget_env_s"), "env-s"),
        _amount(record.get("budget_agent_steps"), "agent-steps"),
        _amount(record.get("cpu_s"), "CPU-s"),
    ]
    if record.get("budget_env_s") == 0:
        parts = parts[:1]
    shown = [p for p in parts if p is not None]
    return f"{method}, {', '.join(shown) if shown else 'budget ' + NOT_RECORDED}"
