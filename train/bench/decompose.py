r"""Error decomposition: how much of a controller's RMS each cause is responsible for.

``masenv bench --decompose`` runs, on the bench's scenario, seeds and horizon, a
chain of rows that each change *one* thing with respect to the previous row and
attributes the RMS change to that thing. Some rows are *oracles*: they use
information no designer has (the true actuator parameters, the true plant without
its actuator nonlinearity, the neighbours' true output rates). They are marked
``privileged`` in every output and are never part of the fair comparison
(:data:`FAIR_ROWS` are the only rows a learned compensator may be ranked against).

Rows (``R[row]`` is the team RMS: mean over agents of each agent's seed-mean RMS
over the bench window, the number of :func:`train.bench.merge.claims`):

=====================  ==========  ==================================================
row                    privileged  what changes w.r.t. the row above
=====================  ==========  ==================================================
``nocomp``             no          ATCBAIC without backlash inverse
                                   (``atcbaic-nocomp``): the reference R_0
``identified``         no          ATCBAIC with the inverse built from the
                                   designer's identified actuator (``atcbaic``)
``adaptive``           no          the adaptive backlash inverse (classical online
                                   anchor), if registered
``oracle-inverse``     yes         ``atcbaic`` whose designer knowledge holds the
                                   *true* actuator (static parameters: the
                                   inverses have no time-varying gaps, so a gap
                                   drift stays uncompensated)
``ideal-actuator``     yes         ``atcbaic-nocomp`` on the same plant with
                                   ``actuator.kind = "none"`` (w = u)
``ideal+neighbours``   yes         as ``ideal-actuator`` with the neighbour term
                                   given the neighbours' *true* outputs and output
                                   rates (``neighbour="broadcast"``; see
                                   :func:`neighbour_oracle_rollout`)
=====================  ==========  ==================================================

Shares of R_0 (they telescope, so the first, fourth and fifth sum to 1):

.. math::

    s_\mathrm{backlash} &= (R_\mathrm{nocomp} - R_\mathrm{ideal}) / R_0 \\
    s_\mathrm{inverse}  &= (R_\mathrm{nocomp} - R_\mathrm{oracle}) / R_0 \\
    s_\mathrm{ident}    &= (R_\mathrm{identified} - R_\mathrm{oracle}) / R_0 \\
    s_\mathrm{chain}    &= (R_\mathrm{ideal} - R_\mathrm{ideal+nbr}) / R_0 \\
    s_\mathrm{rest}     &= R_\mathrm{ideal+nbr} / R_0

``backlash`` is what removing the actuator nonlinearity would win; ``inverse`` the
part an exact (static) inverse wins; ``ident`` what the identification error of the
designer's inverse costs; ``chain`` the consensus-chain estimation error (what
knowing the neighbours' rates would win); ``rest`` delays, observer and network
approximation and the leader-tracking lag that remain. A share can be negative
(e.g. the identified inverse *better* than the oracle one because its slope error
boosts the loop gain; the issue reports that on ``default``).

Privileged channel. The neighbour oracle exists only inside
:func:`neighbour_oracle_rollout`: it overwrites the message entries of the
observation's neighbour slots with :math:`y_k / s` and :math:`\dot y_k / s`
computed from the *core's true state* (``s`` the message scale), right before the
controller reads them. No fair row goes through that function, and nothing it
writes survives the call (the overwrite is on a copy of the observation).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

import controllers
from agents.rollout import BENCH_X0_STD, Rollout
from masenv import scenarios
from masenv.simulator import metrics
from masenv.simulator.config import ActuatorConfig, Scenario
from masenv.simulator.core import BatchedCore
from masenv.simulator.graph import neighbour_table
from masenv.simulator.leader import reference
from masenv.simulator.recorder import TrajectoryRecorder
from masenv.simulator.validation import check_int
from train.bench.settings import DEFAULT_CHUNK

__all__ = [
    "ADAPTIVE_CONTROLLER",
    "FAIR_ROWS",
    "ROWS",
    "SHARES",
    "Decomposition",
    "decompose",
    "ideal_scenario",
    "markdown",
    "neighbour_oracle_rollout",
    "oracle_scenario",
    "row_metrics",
]

#: Registry name of the classical online anchor (adaptive backlash inverse).
ADAPTIVE_CONTROLLER = "atcbaic-adaptive-inverse"


@dataclass(frozen=True, slots=True)
class _Row:
    name: str
    privileged: bool
    what: str


#: Rows of the decomposition in chain order.
ROWS: tuple[_Row, ...] = (
    _Row("nocomp", False, "atcbaic-nocomp (no backlash inverse)"),
    _Row("identified", False, "atcbaic, inverse of the identified actuator"),
    _Row("adaptive", False, f"{ADAPTIVE_CONTROLLER} (online adaptive inverse)"),
    _Row("oracle-inverse", True, "atcbaic, inverse of the TRUE actuator"),
    _Row("ideal-actuator", True, "atcbaic-nocomp, plant with w = u"),
    _Row("ideal+neighbours", True, "ideal actuator + TRUE neighbour outputs/rates"),
)
#: Rows a fair comparison may use (no privileged information).
FAIR_ROWS: tuple[str, ...] = tuple(r.name for r in ROWS if not r.privileged)
#: Share names, in print order.
SHARES: tuple[str, ...] = ("backlash", "inverse", "ident", "chain", "rest")
#: Message entries the neighbour oracle needs (y_k and dy_k/dt).
ORACLE_MESSAGE_DIM = 2


def oracle_scenario(scn: Scenario) -> Scenario:
    """``scn`` with the designer's actuator knowledge replaced by the true actuators.

    Only ``nominal[j].actuator`` changes (the identified channel gain stays), so the
    row differs from ``identified`` by the inverse's parameters alone.
    """
    nominal = tuple(
        dataclasses.replace(nom, actuator=a.actuator)
        for nom, a in zip(scn.nominal, scn.agents, strict=True)
    )
    return scn.replace(nominal=nominal)


def ideal_scenario(scn: Scenario) -> Scenario:
    """``scn`` with every true actuator ideal (``kind="none"``, w = u).

    The designer's knowledge stays as it is (the ``nocomp`` controller ignores the
    identified actuator anyway), so the row differs from ``nocomp`` by the plant's
    actuator alone.
    """
    agents = tuple(
        dataclasses.replace(a, actuator=ActuatorConfig(kind="none")) for a in scn.agents
    )
    return scn.replace(agents=agents)


def _with_messages(scn: Scenario) -> Scenario:
    """``scn`` with a 2-entry message channel (the oracle writes into it)."""
    if scn.comm.message_dim >= ORACLE_MESSAGE_DIM:
        return scn
    comm = dataclasses.replace(scn.comm, message_dim=ORACLE_MESSAGE_DIM)
    return scn.replace(comm=comm)


def neighbour_oracle_rollout(scn: Scenario, seeds: Sequence[int]) -> Rollout:
    """Privileged rollout: ideal actuators, neighbours' true outputs and rates.

    ``atcbaic-nocomp`` with ``neighbour="broadcast"`` and
    ``consensus_signal="estimate"`` reads :math:`\\hat y_k` and
    :math:`\\dot{\\hat y}_k` from the neighbour slots' message entries; here those
    entries are overwritten, every controller period, with the true
    :math:`y_k(t)` and the backward difference of the true output over the last
    plant step, :math:`(y_k(t) - y_k(t - dt)) / dt` (0 at t = 0), both divided by
    the message scale. Communication delays and drops do not apply to these
    values. ``scn`` must run at one plant step per env step.
    """
    scn = _with_messages(ideal_scenario(scn))
    if scn.sim.substeps != 1:
        raise ValueError("neighbour_oracle_rollout: needs sim.substeps == 1")
    ctx = controllers.ControlContext.from_scenario(scn)
    ctrl = controllers.make(
        "atcbaic-nocomp", ctx, neighbour="broadcast", consensus_signal="estimate"
    )
    layout = ctx.layout
    slots, _ = neighbour_table(scn.graph.adjacency, layout.max_in_degree)
    scale = scn.comm.message_scale
    dt = scn.sim.env_dt
    core = BatchedCore(scn, len(seeds))
    obs = core.reset(list(seeds))
    ctrl.reset(len(seeds))
    n_steps = scn.sim.max_steps
    n = scn.size
    rec = TrajectoryRecorder(len(seeds), n, n_steps + 1)
    rec.record(core)
    y_prev = core.x[:, :, 0].copy()
    start = time.perf_counter()
    for k in range(n_steps):
        y_now = core.x[:, :, 0]
        rate = (y_now - y_prev) / dt if k > 0 else np.zeros_like(y_now)
        o = np.array(obs, dtype=np.float64)  # a copy: the oracle never leaks back
        for j in range(n):
            for slot in range(slots.shape[1]):
                nb = slots[j, slot]
                if nb < 0:
                    continue
                base = layout.neighbour(slot) + 2  # after [a_jk, y_k]
                o[:, j, base] = y_now[:, nb] / scale
                o[:, j, base + 1] = rate[:, nb] / scale
        y_prev = y_now.copy()
        obs, _, _ = core.step(ctrl.act(o))
        rec.record(core)
    t = np.arange(n_steps + 1) * dt
    return Rollout(
        t=t,
        y=rec.y,
        y_ref=reference(scn.leader, t)[0],
        u=rec.u,
        w=rec.w,
        diverged=core.diverged.copy(),
        wall=time.perf_counter() - start,
    )


@dataclass(frozen=True, slots=True)
class Decomposition:
    """Result of :func:`decompose`.

    Attributes
    ----------
    scenario : str
        Scenario name.
    agents : tuple of str
        Agent names.
    rows : dict of str to dict
        Per row: ``privileged``, ``what``, ``rms`` (per-agent seed-mean RMS, m),
        ``team_rms`` (mean over agents), ``u_tv`` (per agent), ``diverged``.
    shares : dict of str to float
        The shares of the team RMS of ``nocomp`` (module docstring); ``nan`` where
        a row is missing or diverged.
    agent_shares : dict of str to list of float
        The same shares per agent (of each agent's own ``nocomp`` RMS).
    """

    scenario: str
    agents: tuple[str, ...]
    rows: dict[str, dict[str, Any]]
    shares: dict[str, float]
    agent_shares: dict[str, list[float]]

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible data."""
        return {
            "scenario": self.scenario,
            "agents": list(self.agents),
            "rows": self.rows,
            "shares": self.shares,
            "agent_shares": self.agent_shares,
            "fair_rows": [r for r in FAIR_ROWS if r in self.rows],
        }


def _shares(r: dict[str, Any]) -> dict[str, Any]:
    """Shares from row RMS values ``r[name]`` (floats or arrays)."""
    r0 = r["nocomp"]
    nan = r0 * math.nan

    def diff(a: str, b: str) -> Any:
        if a not in r or b not in r:
            return nan
        return (r[a] - r[b]) / r0

    return {
        "backlash": diff("nocomp", "ideal-actuator"),
        "inverse": diff("nocomp", "oracle-inverse"),
        "ident": diff("identified", "oracle-inverse"),
        "chain": diff("ideal-actuator", "ideal+neighbours"),
        "rest": r["ideal+neighbours"] / r0
        if "ideal+neighbours" in r
        else r0 * math.nan,
    }


def row_metrics(
    scn: Scenario, ro: Rollout, window: tuple[float, float]
) -> dict[str, Any]:
    """Per-agent seed-mean RMS and TV(u), their team means, divergences."""
    return _summary(_per_seed(scn, ro, window))


def _per_seed(
    scn: Scenario, ro: Rollout, window: tuple[float, float]
) -> dict[str, np.ndarray]:
    """Per-seed, per-agent ``rms`` and ``u_tv`` (S, N) and ``diverged`` (S,)."""
    from train.bench.scoring import evaluate

    per = evaluate(scn, ro, window)
    return {
        "rms": per["rms"],
        "u_tv": per["u_tv"],
        "diverged": np.asarray(ro.diverged, dtype=bool),
    }


def _summary(per: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Seed means of per-seed values (:func:`_per_seed`, chunks concatenated)."""
    rms = np.nanmean(per["rms"], axis=0)
    tv = np.nanmean(per["u_tv"], axis=0)
    return {
        "rms": [float(v) for v in rms],
        "team_rms": float(np.mean(rms)),
        "u_tv": [float(v) for v in tv],
        "team_u_tv": float(np.mean(tv)),
        "diverged": int(per["diverged"].sum()),
    }


def _chunked(
    run: Callable[[Sequence[int]], Rollout],
    scn: Scenario,
    seeds: Sequence[int],
    window: tuple[float, float],
    chunk_size: int,
) -> dict[str, Any]:
    """:func:`row_metrics` of ``run`` over ``seeds``, ``chunk_size`` seeds a batch.

    Only one chunk's trajectories are alive at a time, so memory is bounded by
    ``chunk_size``, not by the number of seeds; every seed's metrics are kept and
    averaged at the end (a seed's trajectory does not depend on its batch).
    """
    parts = [
        _per_seed(scn, run(seeds[k : k + chunk_size]), window)
        for k in range(0, len(seeds), chunk_size)
    ]
    return _summary({m: np.concatenate([p[m] for p in parts]) for m in parts[0]})


def decompose(
    scenario: str | Scenario,
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    horizon: float = 40.0,
    *,
    window: tuple[float, float] | None = None,
    x0_std: float = BENCH_X0_STD,
    neighbours: bool = True,
    chunk_size: int = DEFAULT_CHUNK,
) -> Decomposition:
    """Run every row of :data:`ROWS` on ``scenario`` and compute the shares.

    Parameters
    ----------
    scenario : str or Scenario
        Registered name, JSON file or scenario.
    seeds : sequence of int
        Seeds (common random numbers: every row sees the same realisations).
    horizon : float
        Episode length (s).
    window : (float, float), optional
        Metric window; default the bench's (second half).
    x0_std : float
        Initial-state jitter (the bench's default).
    neighbours : bool
        Run the neighbour-oracle row (a Python-loop rollout, slower than the
        others); without it ``chain`` and ``rest`` are ``nan``.
    chunk_size : int
        Seeds per batch of the core (the bench's ``--chunk-size``): memory is
        bounded by it; the result does not depend on it.
    """
    chunk_size = check_int(chunk_size, "decompose.chunk_size", 1)
    from agents.rollout import rollout
    from agents.scripted import ScriptedPolicy
    from train.bench.scoring import bench_scenario

    base = bench_scenario(scenarios.resolve(scenario), horizon, x0_std)
    win = window or metrics.default_window(np.array([0.0, horizon]))
    plans: list[tuple[str, str, Scenario]] = [
        ("nocomp", "atcbaic-nocomp", base),
        ("identified", "atcbaic", base),
    ]
    if ADAPTIVE_CONTROLLER in controllers.names():
        plans.append(("adaptive", ADAPTIVE_CONTROLLER, base))
    plans += [
        ("oracle-inverse", "atcbaic", oracle_scenario(base)),
        ("ideal-actuator", "atcbaic-nocomp", ideal_scenario(base)),
    ]
    info = {r.name: r for r in ROWS}
    rows: dict[str, dict[str, Any]] = {}
    seeds = tuple(seeds)
    for row, ctrl_name, scn in plans:

        def run(
            part: Sequence[int], scn: Scenario = scn, name: str = ctrl_name
        ) -> Rollout:
            ctx = controllers.ControlContext.from_scenario(scn)
            return rollout(scn, ScriptedPolicy(controllers.make(name, ctx)), part)

        rows[row] = {
            "privileged": info[row].privileged,
            "what": info[row].what,
            **_chunked(run, scn, seeds, win, chunk_size),
        }
    if neighbours:
        rows["ideal+neighbours"] = {
            "privileged": True,
            "what": info["ideal+neighbours"].what,
            **_chunked(
                lambda part: neighbour_oracle_rollout(base, part),
                base,
                seeds,
                win,
                chunk_size,
            ),
        }
    team = {k: v["team_rms"] for k, v in rows.items() if not v["diverged"]}
    agent = {k: np.asarray(v["rms"]) for k, v in rows.items() if not v["diverged"]}
    if "nocomp" not in team:
        nan = dict.fromkeys(SHARES, math.nan)
        return Decomposition(
            base.name,
            tuple(a.name for a in base.agents),
            rows,
            nan,
            {k: [math.nan] * base.size for k in SHARES},
        )
    shares = {k: float(v) for k, v in _shares(team).items()}
    per_agent = {k: [float(x) for x in v] for k, v in _shares(agent).items()}
    return Decomposition(
        base.name, tuple(a.name for a in base.agents), rows, shares, per_agent
    )


def markdown(dec: Decomposition | Mapping[str, Any]) -> str:
    """The decomposition (or its :meth:`Decomposition.to_dict`) as markdown tables."""
    doc = dec.to_dict() if isinstance(dec, Decomposition) else dec
    agents = list(doc["agents"])
    head = "| row | privileged | " + " | ".join(agents) + " | team | TV(u) |"
    lines = [
        f"Error decomposition on {doc['scenario']} (RMS in mm; ORACLE rows use "
        "privileged information and are not part of the fair comparison)",
        "",
        head,
        "|" + "---|" * (len(agents) + 4),
    ]
    for name, row in doc["rows"].items():
        mark = "ORACLE" if row["privileged"] else "fair"
        cells = " | ".join(f"{1e3 * v:.2f}" for v in row["rms"])
        div = f" (diverged {row['diverged']})" if row["diverged"] else ""
        lines.append(
            f"| {name}{div} | {mark} | {cells} | {1e3 * row['team_rms']:.2f} | "
            f"{row['team_u_tv']:.1f} |"
        )
    lines += [
        "",
        "| share of RMS(nocomp) | " + " | ".join(agents) + " | team |",
        "|" + "---|" * (len(agents) + 2),
    ]
    for key in SHARES:
        cells = " | ".join(f"{100 * v:.1f} %" for v in doc["agent_shares"][key])
        lines.append(f"| {key} | {cells} | {100 * doc['shares'][key]:.1f} % |")
    return "\n".join(lines)
