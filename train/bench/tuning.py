"""The tuning record of every bench row and the tuned rows' shipped values.

Every row of the results document carries ``"tuning"``: ``{"method",
"budget_env_s", "budget_agent_steps", "cpu_s", "selection_seeds"}`` for a tuned or
trained row (budget: simulated env-seconds of training and validation episodes,
and agent-steps at the row's own control rate), ``{"method": "specification
constants", "budget_env_s": 0}`` for a row run with its specification constants.
The tuned scripted rows (:data:`TUNED_ROWS`) load their constants from
``models/<scenario>/<row>/tuned.json`` or a ``--policy`` directory holding one.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from masenv import scenarios
from train.bench.bundles import policy_path
from train.bench.settings import BenchConfig, BenchError
from train.bench.tuning_info import tuning_info
from train.learn.tune import TUNED_FILE, load_tuned
from train.learn.tune_space import ROWS, options_from_table

__all__ = [
    "TUNED_ROWS",
    "is_tuned_dir",
    "tuned_options",
    "tuning_record",
]

#: Scripted rows whose constants come from a tuning run.
TUNED_ROWS: tuple[str, ...] = tuple(ROWS.values())


def is_tuned_dir(path: str | Path) -> bool:
    """Whether ``path`` is a tuned row (a ``tuned.json`` or a directory with one)."""
    p = Path(path)
    return (p.is_dir() and (p / TUNED_FILE).is_file()) or p.name == TUNED_FILE


def shipped_tuned(scenario: Any) -> tuple[str, ...]:
    """Tuned rows with shipped values for a registered scenario name."""
    if not isinstance(scenario, str) or scenario not in scenarios.names():
        return ()
    return tuple(
        r for r in TUNED_ROWS if (policy_path(scenario, r) / TUNED_FILE).is_file()
    )


def tuned_options(
    rows: tuple[str, ...], scenario: Any, given: dict[str, str]
) -> tuple[dict[str, str], dict[str, dict[str, Any]]]:
    """The ``tuned.json`` of every tuned row listed and the options it sets.

    ``given`` maps a row to a ``--policy`` path; otherwise the shipped file of a
    registered scenario. A :class:`BenchError` (``--policy``) if there is none,
    it cannot be read, or it holds another row.
    """
    paths: dict[str, str] = {}
    options: dict[str, dict[str, Any]] = {}
    for row in rows:
        if row not in TUNED_ROWS:
            continue
        if row in given:
            path = Path(given[row])
        elif isinstance(scenario, str) and scenario in scenarios.names():
            path = policy_path(scenario, row)
        else:
            raise BenchError(
                f"{row}: no shipped tuned values for this scenario; pass "
                "--policy DIR (a masenv tune run)",
                "--policy",
            )
        try:
            doc = load_tuned(path)
            if doc["row"] != row:
                raise ValueError(f"{path}: holds the tuned row {doc['row']!r}")
            options[row] = options_from_table(row, doc["values"])
        except (KeyError, TypeError, ValueError) as exc:
            raise BenchError(f"{row}: {exc}", "--policy") from None
        paths[row] = str(path / TUNED_FILE if path.is_dir() else path)
    return paths, options


def tuning_record(
    cfg: BenchConfig,
    row: str,
    bundle: str | None = None,
    options: Sequence[Any] = (),
) -> dict[str, Any]:
    """The ``tuning`` entry of ``row``: a tuned row's record and values from its
    ``tuned.json``; any other row's from :func:`train.bench.tuning_info.tuning_info`
    (``bundle``: a learned row's policy directory; ``options``: the row's ``--set``
    overrides)."""
    if row in cfg.tuned:
        doc = load_tuned(cfg.tuned[row])
        return {**doc["tuning"], "values": doc["values"]}
    return tuning_info(row, bundle, options)
