"""Run one episode on the batched core and write the trajectory (npz, CSV, PNG).

:func:`simulate` drives :class:`~masenv.simulator.core.BatchedCore` with ``B = 1``
directly
(arrays in, arrays out, no per-agent dicts) under a policy and records every env
step into a :class:`Trajectory`. :func:`save_npz`, :func:`save_csv` and
:func:`plot_trajectory` write it; ``masenv simulate`` (:mod:`train.cli`) is the
command-line front end.

Policies
--------
``zero``
    u = 0 for every agent (open loop: shows the drift and the backlash at rest).
``random``
    Actions drawn uniformly from [-1, 1], seeded by ``seed`` (a stream separate from
    the environment's).
controller names
    Any name of the ``controllers`` package registry (``controllers.make(name, ctx)``
    with ``ctx = controllers.ControlContext.from_scenario(scenario)``). The paper's
    controllers run at the 2 ms plant rate, so for them ``substeps`` defaults to 1
    (the env period equals the plant step); ``zero`` and ``random`` keep the
    scenario's ``substeps`` (10 by default, the 20 ms RL period).

Row convention of a trajectory with ``T = steps + 1`` rows: row ``k`` is time
``t_k = k * env_dt``. ``y``, ``x``, ``w`` and ``obs`` are sampled at ``t_k``;
``u``, ``actions`` and ``reward`` belong to the env step that ends at ``t_k``
(row 0 holds the reset values: ``u = 0``, ``actions = 0``, ``reward = 0``).
"""

from __future__ import annotations

import dataclasses
import io
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from masenv import scenarios
from masenv.simulator.config import Scenario, apply_overrides, scenario_to_json
from masenv.simulator.core import BatchedCore
from masenv.simulator.leader import reference
from masenv.simulator.metrics import default_window, rms
from masenv.simulator.recorder import TrajectoryRecorder
from masenv.simulator.types import FloatArray
from masenv.simulator.validation import MAX_SEED, OptionError, check_int
from train.common.outputs import RunDirectory

__all__ = [
    "BUILTIN_POLICIES",
    "CONTROLLER_SUBSTEPS",
    "CSV_FORMAT",
    "MAX_TRAJECTORY_BYTES",
    "WRITERS",
    "Policy",
    "RandomPolicy",
    "Trajectory",
    "ZeroPolicy",
    "controller_names",
    "csv_columns",
    "make_policy",
    "plot_trajectory",
    "policy_names",
    "prepare",
    "resolve_scenario",
    "rms_tracking_error",
    "save_csv",
    "save_npz",
    "simulate",
    "write_outputs",
]

#: Policies that need no ``controllers`` package.
BUILTIN_POLICIES: tuple[str, ...] = ("zero", "random")
#: Default ``substeps`` for controller policies: one plant step (2 ms) per action.
CONTROLLER_SUBSTEPS = 1
#: Fixed timestamp of the members of an npz archive, so equal data gives equal bytes.
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)
#: Extra entropy word separating the random policy's stream from the env's.
_POLICY_STREAM = 0x5EED
#: printf format of the CSV values (10 significant digits; the npz is lossless).
CSV_FORMAT = "%.10g"
#: Largest trajectory :func:`simulate` records in memory (bytes), checked before
#: anything is allocated: 1 GiB is a 1-hour episode of the default scenario at 2 ms.
MAX_TRAJECTORY_BYTES = 2**30


# ------------------------------------------------------------------------ policies
@runtime_checkable
class Policy(Protocol):
    """A batched policy: the same interface as ``controllers.Controller``.

    ``act`` maps observations of shape (B, N, obs_dim), float64, to actions of shape
    (B, N, 1 + message_dim) in [-1, 1].
    """

    name: str

    def reset(self, num_envs: int) -> None:
        """Reset the internal state for ``num_envs`` environments."""
        ...

    def act(self, obs: npt.NDArray[np.floating]) -> FloatArray:
        """Actions of every agent of every env for one env step."""
        ...


class ZeroPolicy:
    """u = 0 and zero messages for every agent.

    Parameters
    ----------
    n_agents : int
        Number of followers N.
    action_dim : int
        Action length per agent (1 + message_dim).
    """

    name = "zero"

    def __init__(self, n_agents: int, action_dim: int) -> None:
        self.n_agents = n_agents
        self.action_dim = action_dim
        self._num_envs = 1

    def reset(self, num_envs: int) -> None:
        """Remember the batch size."""
        self._num_envs = num_envs

    def act(self, obs: npt.NDArray[np.floating]) -> FloatArray:
        """Return zeros of shape (B, N, action_dim)."""
        return np.zeros((obs.shape[0], self.n_agents, self.action_dim))


class RandomPolicy:
    """Seeded uniform actions in [-1, 1].

    Parameters
    ----------
    n_agents : int
        Number of followers N.
    action_dim : int
        Action length per agent (1 + message_dim).
    seed : int
        Seed of the policy's own generator; :meth:`reset` restarts the stream, so
        every episode with the same seed sees the same actions.
    """

    name = "random"

    def __init__(self, n_agents: int, action_dim: int, seed: int) -> None:
        self.n_agents = n_agents
        self.action_dim = action_dim
        self.seed = int(seed)
        self._rng = self._new_rng()

    def _new_rng(self) -> np.random.Generator:
        return np.random.default_rng([self.seed, _POLICY_STREAM])

    def reset(self, num_envs: int) -> None:
        """Restart the random stream."""
        self._rng = self._new_rng()

    def act(self, obs: npt.NDArray[np.floating]) -> FloatArray:
        """Draw actions of shape (B, N, action_dim) uniformly in [-1, 1]."""
        shape = (obs.shape[0], self.n_agents, self.action_dim)
        return self._rng.uniform(-1.0, 1.0, size=shape)


def _controllers_module() -> Any:
    """The ``controllers`` package if it offers a registry (``make``), else None."""
    try:
        import controllers
    except ImportError:
        return None
    return controllers if callable(getattr(controllers, "make", None)) else None


def controller_names() -> list[str]:
    """Names in the ``controllers`` registry (empty if it does not exist yet)."""
    mod = _controllers_module()
    if mod is None:
        return []
    names = getattr(mod, "names", None)
    return [str(n) for n in names()] if callable(names) else []


def policy_names() -> list[str]:
    """Every policy name :func:`make_policy` accepts."""
    return [*BUILTIN_POLICIES, *controller_names()]


def _unknown_policy(name: str, reason: str = "") -> ValueError:
    known = ", ".join(policy_names())
    extra = f" ({reason})" if reason else ""
    return ValueError(f"unknown policy {name!r}{extra}; known policies: {known}")


def make_policy(name: str, scenario: Scenario, seed: int = 0) -> Policy:
    """Build a policy by name for a scenario.

    Parameters
    ----------
    name : str
        ``"zero"``, ``"random"`` or a name of the ``controllers`` registry.
    scenario : Scenario
        Scenario the policy acts on (controllers see only its designer-visible part,
        through ``controllers.ControlContext.from_scenario``).
    seed : int, optional
        Seed of the ``random`` policy.

    Returns
    -------
    Policy
        An object with ``reset(num_envs)`` and ``act(obs) -> actions``.

    Raises
    ------
    ValueError
        If the name is unknown; the message lists the known policies.
    """
    n, dim = scenario.size, 1 + scenario.comm.message_dim
    if name == "zero":
        return ZeroPolicy(n, dim)
    if name == "random":
        return RandomPolicy(n, dim, seed)
    mod = _controllers_module()
    if mod is None:
        raise _unknown_policy(name, "the controllers registry is not available")
    known = controller_names()
    if known and name not in known:
        raise _unknown_policy(name)
    ctx = mod.ControlContext.from_scenario(scenario)
    try:
        ctrl = mod.make(name, ctx)
    except KeyError as exc:
        raise _unknown_policy(name) from exc
    if not isinstance(ctrl, Policy):
        raise TypeError(f"controllers.make({name!r}) returned {type(ctrl).__name__}")
    return ctrl


def _is_builtin(policy: str | Policy) -> bool:
    return isinstance(policy, str) and policy in BUILTIN_POLICIES


def resolve_scenario(
    scenario: str | Scenario,
    policy: str | Policy = "zero",
    *,
    horizon: float | None = None,
    substeps: int | None = None,
) -> Scenario:
    """Scenario after the ``horizon`` and ``substeps`` overrides of :func:`simulate`.

    Parameters
    ----------
    scenario : str or Scenario
        Registered name or scenario.
    policy : str or Policy, optional
        Controller names (not ``zero``/``random``) default to
        :data:`CONTROLLER_SUBSTEPS` substeps; policy objects and the built-in
        policies keep the scenario's value.
    horizon : float, optional
        Episode length (s).
    substeps : int, optional
        Plant steps per env step.

    Returns
    -------
    Scenario
        The validated scenario that will be simulated.
    """
    try:
        scn = scenarios.resolve(scenario)
    except (TypeError, ValueError) as exc:
        raise OptionError(str(exc), "--scenario") from None
    if substeps is None and isinstance(policy, str) and not _is_builtin(policy):
        substeps = CONTROLLER_SUBSTEPS
    # substeps first: a horizon is checked against the final env period
    for key, value, option in (
        ("substeps", substeps, "--substeps"),
        ("horizon", horizon, "--horizon"),
    ):
        if value is None:
            continue
        try:
            scn = apply_overrides(scn, {key: value})
        except (TypeError, ValueError) as exc:
            raise OptionError(str(exc), option) from None
    return scn


@dataclass(frozen=True, slots=True)
class Prepared:
    """A checked simulation: everything :func:`simulate` needs, nothing run yet."""

    scenario: Scenario
    policy: Policy
    seed: int
    steps: int


def trajectory_bytes(scn: Scenario, steps: int) -> int:
    """Bytes the arrays of a :class:`Trajectory` of ``steps`` env steps occupy."""
    from masenv.simulator.layout import ObsLayout

    n, n_max = scn.size, max(a.order for a in scn.agents)
    dim = 1 + scn.comm.message_dim
    per_row = 8 * (2 + n * (5 + n_max + dim)) + 4 * n * ObsLayout.for_scenario(scn).size
    return (steps + 1) * per_row


def prepare(
    scenario: str | Scenario = "default",
    policy: str | Policy = "zero",
    seed: Any = 0,
    *,
    horizon: float | None = None,
    substeps: int | None = None,
    steps: int | None = None,
) -> Prepared:
    """Check every input of :func:`simulate` before anything runs or is allocated.

    Raises
    ------
    masenv.simulator.validation.OptionError
        Naming the CLI option at fault (``--scenario``, ``--policy``, ``--seed``,
        ``--horizon``, ``--substeps``): an unknown scenario or policy, a seed
        outside ``[0, 2**63 - 1]``, invalid overrides, or a trajectory larger than
        :data:`MAX_TRAJECTORY_BYTES`.
    """
    try:
        seed_ = check_int(seed, "seed", 0, MAX_SEED)
    except (TypeError, ValueError) as exc:
        raise OptionError(str(exc), "--seed") from None
    scn = resolve_scenario(scenario, policy, horizon=horizon, substeps=substeps)
    try:
        pol = make_policy(policy, scn, seed_) if isinstance(policy, str) else policy
    except ValueError as exc:
        raise OptionError(str(exc), "--policy") from None
    try:
        n_steps = scn.sim.max_steps if steps is None else check_int(steps, "steps", 1)
    except (TypeError, ValueError) as exc:
        raise OptionError(str(exc), "--horizon") from None
    need = trajectory_bytes(scn, n_steps)
    if need > MAX_TRAJECTORY_BYTES:
        raise OptionError(
            f"{n_steps} env steps record {need / 2**30:.1f} GiB > "
            f"{MAX_TRAJECTORY_BYTES / 2**30:g} GiB; use a shorter horizon or more "
            "substeps",
            "--horizon",
        )
    return Prepared(scenario=scn, policy=pol, seed=seed_, steps=n_steps)


# ---------------------------------------------------------------------- trajectory
@dataclass(frozen=True, slots=True, kw_only=True)
class Trajectory:
    """One recorded episode; ``T = steps + 1`` rows (see the module docstring).

    Attributes
    ----------
    t : ndarray, shape (T,)
        Time (s).
    y : ndarray, shape (T, N)
        True outputs :math:`y_j = x_{j,1}`.
    y_ref : ndarray, shape (T,)
        Leader output :math:`y_r(t)`.
    u : ndarray, shape (T, N)
        Commands (physical units) held over the step ending at ``t``.
    w : ndarray, shape (T, N)
        Actuator outputs :math:`w(u_j)` at ``t``.
    x : ndarray, shape (T, N, n_max)
        True states, zero-padded beyond each agent's order.
    obs : ndarray, shape (T, N, obs_dim), float32
        Observations at ``t`` (what the policy saw).
    actions : ndarray, shape (T, N, 1 + message_dim)
        Normalised actions applied over the step ending at ``t`` (after clipping).
    reward : ndarray, shape (T, N)
        Rewards of the step ending at ``t``.
    orders : ndarray of int, shape (N,)
        Order :math:`n_j` of every agent.
    agents : tuple of str
        Agent ids ``follower_0 ...``.
    scenario_json : str
        The simulated scenario (after overrides) as
        :func:`masenv.simulator.config.scenario_to_json` text.
    policy : str
        Policy name.
    seed : int
        Environment seed.
    dt : float
        Env period (s): ``substeps * sim.dt``.
    diverged : bool
        Whether the episode stopped early because the state diverged.
    clipped_steps : int
        Number of env steps in which the policy returned an out-of-box action.
    """

    t: FloatArray
    y: FloatArray
    y_ref: FloatArray
    u: FloatArray
    w: FloatArray
    x: FloatArray
    obs: npt.NDArray[np.float32]
    actions: FloatArray
    reward: FloatArray
    orders: npt.NDArray[np.int64]
    agents: tuple[str, ...]
    scenario_json: str
    policy: str
    seed: int
    dt: float
    diverged: bool
    clipped_steps: int

    @property
    def num_steps(self) -> int:
        """Number of env steps taken (``T - 1``)."""
        return int(self.t.shape[0]) - 1

    @property
    def tracking_error(self) -> FloatArray:
        """:math:`e_j = y_j - y_r`, shape (T, N)."""
        return self.y - self.y_ref[:, None]


def simulate(
    scenario: str | Scenario = "default",
    policy: str | Policy = "zero",
    seed: int = 0,
    *,
    horizon: float | None = None,
    substeps: int | None = None,
    steps: int | None = None,
) -> Trajectory:
    """Run one episode of a scenario under a policy on the batched core (B = 1).

    Parameters
    ----------
    scenario : str or Scenario, optional
        Registered scenario name, scenario JSON file, or a scenario.
    policy : str or Policy, optional
        ``"zero"``, ``"random"``, a ``controllers`` registry name, or a policy object.
    seed : int, optional
        Environment seed (and the ``random`` policy's seed), in ``[0, 2**63 - 1]``.
    horizon : float, optional
        Episode length in seconds (default: the scenario's ``sim.horizon``).
    substeps : int, optional
        Plant steps per env step (default: the scenario's, or
        :data:`CONTROLLER_SUBSTEPS` for controller names).
    steps : int, optional
        Number of env steps (default: ``sim.max_steps`` of the resolved scenario).

    Returns
    -------
    Trajectory
        The recorded episode; shorter than ``steps + 1`` rows if the state diverged.

    Raises
    ------
    ValueError
        Unknown scenario or policy, invalid overrides or seed (an
        :class:`~masenv.simulator.validation.OptionError`, see :func:`prepare`, raised
        before
        anything is allocated), or a policy that returns NaN/inf or wrongly shaped
        actions.
    """
    prep = prepare(
        scenario, policy, seed, horizon=horizon, substeps=substeps, steps=steps
    )
    scn, pol, seed, n_steps = prep.scenario, prep.policy, prep.seed, prep.steps
    core = BatchedCore(scn, 1)
    n_rows = n_steps + 1
    n, n_max, dim = core.n_agents, core.x.shape[2], core.action_dim
    rec = TrajectoryRecorder(1, n, n_rows, n_states=n_max)
    obs_hist = np.zeros((n_rows, n, core.layout.size), dtype=np.float32)
    act_hist = np.zeros((n_rows, n, dim))
    rew = np.zeros((n_rows, n))

    obs = core.reset([seed])
    pol.reset(1)

    def record(k: int, o: np.ndarray) -> None:
        rec.record(core)
        obs_hist[k] = o[0]

    record(0, obs)
    last, diverged, clipped_steps = 0, False, 0
    for k in range(1, n_rows):
        a = _checked_actions(pol, pol.act(obs.astype(np.float64)), (1, n, dim))
        if (np.abs(a) > 1.0).any():
            clipped_steps += 1
            a = np.clip(a, -1.0, 1.0)
        obs, r, div = core.step(a)
        record(k, obs)
        act_hist[k] = a[0]
        rew[k] = r[0]
        last = k
        if div[0]:
            diverged = True
            break
    rows = slice(0, last + 1)
    assert rec.t is not None  # recorded with n_states
    assert rec.x is not None
    t = rec.t[0, rows].copy()
    return Trajectory(
        t=t,
        y=rec.y[0, rows].copy(),
        y_ref=reference(scn.leader, t)[0],
        u=rec.u[0, rows].copy(),
        w=rec.w[0, rows].copy(),
        x=rec.x[0, rows].copy(),
        obs=obs_hist[rows].copy(),
        actions=act_hist[rows].copy(),
        reward=rew[rows].copy(),
        orders=np.array([a.order for a in scn.agents], dtype=np.int64),
        agents=tuple(f"follower_{j}" for j in range(n)),
        scenario_json=scenario_to_json(scn),
        policy=str(getattr(pol, "name", type(pol).__name__)),
        seed=int(seed),
        dt=scn.sim.env_dt,
        diverged=diverged,
        clipped_steps=clipped_steps,
    )


def _checked_actions(pol: Policy, a: Any, shape: tuple[int, int, int]) -> FloatArray:
    arr = np.asarray(a, dtype=np.float64)
    name = getattr(pol, "name", type(pol).__name__)
    if arr.shape != shape:
        raise ValueError(f"policy {name!r}: actions of shape {arr.shape}, need {shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"policy {name!r}: returned NaN or inf actions")
    return arr


def rms_tracking_error(traj: Trajectory, fraction: float = 0.5) -> FloatArray:
    """Per-agent RMS tracking error over the last ``fraction`` of the episode.

    Parameters
    ----------
    traj : Trajectory
        Recorded episode (at least two rows).
    fraction : float, optional
        Share of the episode at its end (default: the second half).

    Returns
    -------
    ndarray, shape (N,)
        :func:`masenv.simulator.metrics.rms` of ``y - y_ref`` over the window.
    """
    return rms(traj.tracking_error, traj.t, default_window(traj.t, fraction))


# ------------------------------------------------------------------------- writers
def _npz_arrays(traj: Trajectory) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for f in dataclasses.fields(traj):
        value = getattr(traj, f.name)
        if f.name == "scenario_json":
            out["scenario"] = np.array(value)
        elif f.name == "agents":
            out[f.name] = np.array(value, dtype=str)
        else:
            out[f.name] = np.asarray(value)
    return out


def save_npz(traj: Trajectory, path: str | Path) -> Path:
    """Write a trajectory as a compressed ``.npz`` (byte-identical for equal data).

    Every :class:`Trajectory` field becomes an array of the same name, except
    ``scenario_json``, stored as the 0-d string array ``scenario``. Nothing is
    pickled: ``np.load(path)`` (with the default ``allow_pickle=False``) reads it.

    Parameters
    ----------
    traj : Trajectory
        Recorded episode.
    path : str or Path
        Output file.

    Returns
    -------
    Path
        The written file.
    """
    out = Path(path)
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, arr in _npz_arrays(traj).items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            buf = io.BytesIO()
            np.lib.format.write_array(buf, arr, allow_pickle=False)
            zf.writestr(info, buf.getvalue())
    return out


def csv_columns(traj: Trajectory) -> list[str]:
    """Column names of :func:`save_csv` (wide format)."""
    cols = ["t", "y_ref"]
    for prefix in ("y", "e", "u", "w", "reward"):
        cols += [f"{prefix}_{a}" for a in traj.agents]
    return cols


def save_csv(traj: Trajectory, path: str | Path) -> Path:
    """Write a trajectory as a wide CSV with a header row.

    One row per time sample; columns ``t, y_ref`` then ``y_<agent>``, ``e_<agent>``
    (tracking error), ``u_<agent>``, ``w_<agent>`` and ``reward_<agent>`` for every
    agent, values with :data:`CSV_FORMAT` (use the npz for exact values).

    Parameters
    ----------
    traj : Trajectory
        Recorded episode.
    path : str or Path
        Output file.

    Returns
    -------
    Path
        The written file.
    """
    out = Path(path)
    table = np.column_stack(
        [traj.t, traj.y_ref, traj.y, traj.tracking_error, traj.u, traj.w, traj.reward]
    )
    np.savetxt(
        out,
        table,
        fmt=CSV_FORMAT,
        delimiter=",",
        header=",".join(csv_columns(traj)),
        comments="",
    )
    return out


def plot_trajectory(traj: Trajectory, path: str | Path, dpi: int = 110) -> Path:
    """Plot outputs vs leader, tracking errors, u and w over time, and w(u).

    The w(u) panel shows the second half of the episode (the steady state), where
    the backlash gap is visible at the scale of the commands.

    Uses matplotlib's Agg canvas directly (no pyplot, no window); matplotlib is
    imported here only (the ``plot`` extra).

    Parameters
    ----------
    traj : Trajectory
        Recorded episode.
    path : str or Path
        Output file (PNG).
    dpi : int, optional
        Resolution.

    Returns
    -------
    Path
        The written file.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 7.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots(2, 2, sharex=False)
    colours = [f"C{j % 10}" for j in range(len(traj.agents))]
    labels = list(traj.agents)
    (ax_y, ax_e), (ax_u, ax_w) = ax
    # w(u) over the second half: the steady state, where the backlash loops show
    late = slice(max(1, traj.t.shape[0] // 2), None)
    ax_y.plot(traj.t, traj.y_ref, color="black", lw=2.0, ls="--", label="leader $y_r$")
    for j, c in enumerate(colours):
        ax_y.plot(traj.t, traj.y[:, j], color=c, lw=1.0, label=labels[j])
        ax_e.plot(traj.t, traj.tracking_error[:, j], color=c, lw=1.0)
        ax_u.plot(traj.t[1:], traj.u[1:, j], color=c, lw=1.0, ls=":")
        ax_u.plot(traj.t, traj.w[:, j], color=c, lw=1.0)
        ax_w.plot(traj.u[late, j], traj.w[late, j], color=c, lw=0.8)
    ax_y.set(title="outputs vs leader", xlabel="t (s)", ylabel="y")
    ax_e.set(title="tracking error $y_j - y_r$", xlabel="t (s)", ylabel="e")
    ax_e.axhline(0.0, color="grey", lw=0.5)
    ax_u.set(
        title="command u (dotted) and actuator output w (solid)",
        xlabel="t (s)",
        ylabel="u, w",
    )
    ax_w.set(
        title="actuator characteristic w(u), second half",
        xlabel="u",
        ylabel="w",
    )
    if len(labels) <= 10:
        ax_y.legend(fontsize="small", loc="upper right")
    state = "diverged" if traj.diverged else f"{traj.num_steps} steps"
    fig.suptitle(
        f"policy {traj.policy}, seed {traj.seed}, env period {traj.dt * 1e3:g} ms, "
        f"{state}"
    )
    out = Path(path)
    fig.savefig(out, dpi=dpi)
    return out


#: Writers of :func:`write_outputs` by format name (file ``trajectory.<name>``).
WRITERS: Mapping[str, Callable[[Trajectory, Path], Path]] = {
    "npz": save_npz,
    "csv": save_csv,
    "png": plot_trajectory,
}


def write_outputs(
    traj: Trajectory,
    out_dir: str | Path,
    formats: tuple[str, ...],
    command: str = "",
) -> list[Path]:
    """Write ``trajectory.<fmt>`` for every format into ``out_dir`` atomically.

    The files are written into a staging directory next to ``out_dir`` that
    replaces it only once every file is complete (:class:`train.common.outputs.
    RunDirectory`, with a manifest); an interrupted write leaves ``out_dir`` as it
    was. ``out_dir`` must be new, empty, or an earlier run's output.

    Parameters
    ----------
    traj : Trajectory
        Recorded episode.
    out_dir : str or Path
        Output directory.
    formats : tuple of str
        Keys of :data:`WRITERS` (``npz``, ``csv``, ``png``).
    command : str, optional
        Command line stored in the manifest.

    Returns
    -------
    list of Path
        The written files (at their final place), in the order of ``formats``.
    """
    unknown = [f for f in formats if f not in WRITERS]
    if unknown:
        raise ValueError(f"unknown format(s) {unknown}; known: {', '.join(WRITERS)}")
    with RunDirectory(out_dir, "simulate", command=command) as run_dir:
        names = [
            WRITERS[f](traj, run_dir.path / f"trajectory.{f}").name for f in formats
        ]
        final = run_dir.commit()
    return [final / name for name in names]
