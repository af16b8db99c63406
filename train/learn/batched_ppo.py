r"""Batched on-policy PPO on the compiled core: IPPO and MAPPO with one shared actor.

Pipeline, per iteration (``T = n_steps`` env steps of ``B = num_envs`` copies, N
agents each, so ``T B N`` agent-steps)::

    BatchedCore (B copies) -> LearnerStepper (command scale, features)
      -> InputBinding (policy inputs, kind one-hot) -> GaussianActor (shared)

The actor (:class:`agents.torch_policy.GaussianActor`) acts for every agent of
every copy in one call; agents are told apart by the ``kind`` one-hot of the policy
input (parameter sharing with agent-kind conditioning). By default the input
holds relative signals only (:data:`POLICY_ENTRIES`: the linear ``ars`` row's
features) and the view applies the identified actuator inverse
(:data:`DEFAULT_OPTIONS`): with the absolute outputs in the input and the raw
reward, this trainer made validation RMS *worse* (1.27 -> 5.7 m on ``nominal``
in 430k agent-steps, at 4 epochs of 2 minibatches). The critic is an MLP on
the agent's policy input (``critic="local"``: IPPO) or on the policy input followed
by the copy's global state of :class:`masenv.simulator.layout.StateLayout`
(``critic="central"``: MAPPO, the agent-specific global state of Yu et al. 2022).
The state is a training device only: it never reaches the actor, and the bundle
(:class:`agents.torch_policy.TorchPolicy`) holds the actor alone.

Learning rule (per sample: advantage A, ratio rho = pi(a|s) / pi_old(a|s)):

.. math::

    \delta_t = r_t + \gamma (1 - d^{term}_t) V(s_{t+1}) - V(s_t), \qquad
    A_t = \delta_t + \gamma \lambda (1 - d_t) A_{t+1},

    L = -\min(\rho A, \mathrm{clip}(\rho, 1 \pm \epsilon) A)
        + c_v (V - \hat R)^2 - c_e H + \lambda_T \lVert\mu(s_{t+1}) - \mu(s_t)\rVert^2,

with ``d`` every episode end (horizon or divergence) and ``d^term`` divergence
only: at the horizon the value of the true last observation is bootstrapped
(time limits are not terminal). The last term is the temporal smoothness term of
CAPS (Mysore et al. 2021, optional). Advantages are normalised per minibatch;
rewards are divided by a running standard deviation of the discounted return
(optional), so the value targets stay O(1) whatever the reward's units.

Why not TorchRL's ``ClipPPOLoss``/``GAE`` modules: the data are already dense
arrays ``(T, B N, .)`` from one compiled call per step; the TensorDict plumbing
would add per-call overhead and a second copy of every batch, for a loss of ten
lines. The advantage recursion is tested against TorchRL's functional
``generalized_advantage_estimate`` and the loss against a hand computation.

Recipe options (each a field of :class:`BatchedPPOConfig`; the defaults are the
shipped recipe, :mod:`train.learn.batched_config`, its ablation in ``docs/rl.md``):
the reward ``-log(1 + eps^2 / eps0^2)`` of the leader error (``reward="log"``) or
of the measured consensus error xi (``"log_xi"``, the default; the shift by
``log eps0^2`` makes it 0 at zero error and keeps a gradient of order
``1 / eps0`` down to ``eps ~ eps0``), a per-kind TV term of the reward
(``tv_weight_by_kind``), input scales that are fixed designer constants with
signed-log blocks (``input_norm="fixed"``, the default), from a warm-up rollout
(``"warmup"``) or running, a fixed exploration std (``learn_std=False``),
desynchronised episode ends (``stagger``: the first episode of copy b ends after
a uniform random number of steps, so the batch covers every phase of the episode
at every iteration), the transient masked from the policy loss
(``mask_seconds``), gamma and the CAPS weight.

Batch shape: the recipe's 64 copies x 128 steps per rollout, 10 epochs of 20
minibatches, learns on ``default`` (3.22 -> 0.27 m in 2M agent-steps without the
CAPS term, the learning test). At 64 copies x 32 steps with the earlier defaults
(synchronised short rollouts: every batch is one phase of the episode) 225k
agent-steps did not learn on ``nominal`` (0.72 -> 0.86 m).

Seeds: copy b is seeded with ``seed_offset + seed + b`` once (later episodes
continue its stream); validation uses ``eval_seeds``; the benchmark's test seeds
0..4 are refused for both.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.learned_rollout import learner_view, rollout_learned
from agents.policy_input import PolicyInput, default_entries
from agents.policy_input import entries_of as _entries_of
from agents.torch_policy import (
    GaussianActor,
    TorchPolicy,
    mlp,
    orthogonal_init,
)
from masenv import scenarios
from masenv.clients.infos import divergence_reward
from masenv.simulator import metrics
from masenv.simulator.config import Scenario
from masenv.simulator.core import BatchedCore
from masenv.simulator.layout import StateLayout
from masenv.simulator.leader import reference
from train.learn.batched_config import (
    CRITICS,
    DEFAULT_OPTIONS,
    INPUT_NORMS,
    KIND_OF_CRITIC,
    MIN_INPUT_SCALE,
    POLICY_ENTRIES,
    REWARDS,
    VAR_EPS,
    BatchedPPOConfig,
    selection_score,
)
from train.learn.batched_config import config_error as _fail
from train.learn.halves import Halves
from train.learn.ppo_algebra import gae, gaussian_logp, ppo_loss, rows

__all__ = [
    "CRITICS",
    "DEFAULT_OPTIONS",
    "INPUT_NORMS",
    "KIND_OF_CRITIC",
    "MIN_INPUT_SCALE",
    "POLICY_ENTRIES",
    "REWARDS",
    "VAR_EPS",
    "BatchedPPO",
    "BatchedPPOConfig",
    "RunningStats",
    "gae",
    "ppo_loss",
    "train",
]


#: Validation log of a run with an output directory (one entry per validation).
HISTORY_FILE = "history.json"


# ------------------------------------------------------------------ statistics
class RunningStats:
    """Running mean and variance of vectors (parallel merge of batch moments)."""

    def __init__(self, size: int) -> None:
        self.mean = np.zeros(size)
        self.var = np.ones(size)
        self.count = 0.0

    def update(self, batch: np.ndarray) -> None:
        """Merge the moments of ``batch`` (M, size)."""
        arr = np.asarray(batch, dtype=np.float64).reshape(-1, self.mean.shape[0])
        n = float(arr.shape[0])
        if n == 0:
            return
        mean, var = arr.mean(axis=0), arr.var(axis=0)
        if self.count == 0:
            self.mean, self.var, self.count = mean, var, n
            return
        total = self.count + n
        delta = mean - self.mean
        m2 = self.var * self.count + var * n + delta**2 * self.count * n / total
        self.mean = self.mean + delta * n / total
        self.var = m2 / total
        self.count = total

    def scale(self) -> np.ndarray:
        """Standard deviations, floored at :data:`MIN_INPUT_SCALE`."""
        return np.maximum(np.sqrt(self.var + VAR_EPS), MIN_INPUT_SCALE)


# ------------------------------------------------------------------ the trainer
def training_scenario(cfg: BatchedPPOConfig) -> Scenario:
    """``cfg.scenario`` with the run's episode length and initial jitter."""
    scn = scenarios.resolve(cfg.scenario)
    horizon = scn.sim.horizon if cfg.episode_seconds is None else cfg.episode_seconds
    sim = dataclasses.replace(scn.sim, horizon=horizon, x0_std=cfg.x0_std)
    return scn.replace(sim=sim)


def _block_slice(pin: PolicyInput, name: str, field_name: str) -> slice:
    """Entries of block ``name`` in the policy input (ValueError naming the field)."""
    if name not in pin.entries:
        raise _fail(field_name, f"{name!r} is not a policy-input block {pin.entries}")
    i = pin.entries.index(name)
    width = pin.widths[i] * (pin.max_neighbours if pin.per_neighbour[i] else 1)
    start = pin.offset(name)
    return slice(start, start + width)


def _fixed_scale_vector(
    cfg: BatchedPPOConfig, pin: PolicyInput
) -> tuple[np.ndarray, np.ndarray]:
    """Per-entry divisors of ``input_norm="fixed"`` (1 outside ``input_scales``)
    and the signed-log mask (``input_symlog``).

    Raises
    ------
    ValueError
        For a block of ``input_scales`` or ``input_symlog`` the policy input does
        not read.
    """
    scale = np.ones(pin.size)
    symlog = np.zeros(pin.size, dtype=bool)
    if cfg.input_norm != "fixed":  # the fields are read by the fixed mode only
        return scale, symlog
    for name, value in cfg.input_scales:
        scale[_block_slice(pin, name, "input_scales")] = value
    for name in cfg.input_symlog:
        symlog[_block_slice(pin, name, "input_symlog")] = True
    return scale, symlog


class BatchedPPO:
    """The trainer: rollouts of all copies at once, then PPO epochs.

    Parameters
    ----------
    config : BatchedPPOConfig
        The run.
    stepper_factory : callable, optional
        Replaces the learner-view stepper after the policy input is bound (the
        throughput benchmark's zero-cost stepper of the same sizes).
    """

    def __init__(
        self,
        config: BatchedPPOConfig,
        stepper_factory: Callable[[Any], Any] | None = None,
    ) -> None:
        if not isinstance(config, BatchedPPOConfig):
            raise TypeError("BatchedPPO.config: expected BatchedPPOConfig")
        cfg = self.config = config
        # from 2 threads on: the update's halves side by side (train.learn.halves)
        torch.set_num_threads(max(1, cfg.threads // 2))
        self._halves = Halves(cfg.threads >= 2)
        self.scenario = scn = training_scenario(cfg)
        real = learner_view(BatchedCore(scn, cfg.num_envs), cfg.options)
        names = cfg.policy_entries or default_entries(cfg.kind, real)
        source = _entries_of(real)
        self.policy_input = PolicyInput.for_source(
            names, source, scn, cfg.max_neighbours
        )
        self.binding = self.policy_input.bind(source, scn)
        self.stepper = real if stepper_factory is None else stepper_factory(real)
        table = dict(cfg.tv_weight_by_kind)
        self._tv_w = np.array([table.get(ag.kind, 0.0) for ag in scn.agents])
        self._xi_col = -1
        if cfg.reward == "log_xi":
            cols = {e.name: e.start for e in source}
            if "xi" not in cols:
                raise _fail("reward", '"log_xi" needs the view\'s "xi" feature')
            self._xi_col = cols["xi"]
        self.n_agents = n = real.n_agents
        self.action_dim = real.action_dim
        self.episode_steps = real.max_steps
        p = self.policy_input.size
        self.state_layout = StateLayout.for_scenario(scn)
        self._state_bounds = self.state_layout.bounds(scn)
        s = self.state_layout.size if cfg.critic == "central" else 0
        self.critic_dim = p + s
        torch.manual_seed(cfg.seed)
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.np_rng = np.random.default_rng(cfg.seed)
        self.actor = GaussianActor(
            p, cfg.hidden, self.action_dim, cfg.activation, cfg.log_std_init
        )
        self.actor.log_std.requires_grad_(cfg.learn_std)
        width = cfg.critic_hidden[-1] if cfg.critic_hidden else self.critic_dim
        body = mlp(self.critic_dim, cfg.critic_hidden, cfg.activation)
        head = torch.nn.Linear(width, 1)
        orthogonal_init(body, head, 1.0)
        self.critic = torch.nn.Sequential(body, head)
        self.critic_stats = RunningStats(self.critic_dim)
        self.input_stats = RunningStats(p)
        self._fixed_scale, symlog = _fixed_scale_vector(cfg, self.policy_input)
        self._critic_symlog = torch.zeros(self.critic_dim, dtype=torch.bool)
        self._critic_symlog[:p] = torch.from_numpy(symlog)
        self._critic_loc = torch.zeros(self.critic_dim)
        self._critic_scale = torch.ones(self.critic_dim)
        params = [q for q in self.actor.parameters() if q.requires_grad]
        params += list(self.critic.parameters())
        # foreach: one fused kernel per moment over all tensors (the same arithmetic)
        self.optimizer = torch.optim.Adam(
            params, lr=cfg.learning_rate, eps=1e-5, foreach=True
        )
        # reward scale: running std of the discounted return of every agent stream
        self.ret_stats = RunningStats(1)
        self._ret = np.zeros((cfg.num_envs, n))
        # leader on the env-step grid (the kernels' time: step * substeps * dt)
        k = np.arange(self.episode_steps + 1) * scn.sim.substeps
        y_r, yd_r, _ = reference(scn.leader, k * scn.sim.dt)
        self._y_ref, self._yd_ref = y_r, yd_r
        self._penalty = self._divergence_reward()
        self.env_steps = 0
        self.agent_steps = 0
        self.iterations = 0
        self._started = False

    # ------------------------------------------------------------ env plumbing
    def _divergence_reward(self) -> float:
        cfg, scn = self.config, self.scenario
        if cfg.reward == "env":
            return divergence_reward(scn)
        worst = math.log1p((scn.sim.state_bound / cfg.log_eps0) ** 2)
        return -worst / (1.0 - cfg.gamma) if cfg.gamma < 1 else -worst

    def _reward(self, env_reward: np.ndarray, raw: np.ndarray) -> np.ndarray:
        if self.config.reward == "env":
            return np.asarray(env_reward, dtype=np.float64)
        if self.config.reward == "log_xi":
            xi = np.asarray(raw[:, :, self._xi_col], dtype=np.float64)
            return -np.log1p((xi / self.config.log_eps0) ** 2)
        y = self.stepper.x[:, :, 0]
        err = y - self._y_ref[self._k][:, None]
        return -np.log1p((err / self.config.log_eps0) ** 2)

    def _critic_input(self, pin: np.ndarray) -> np.ndarray:
        if self.config.critic == "local":
            return pin
        st = self.stepper
        idx = self._k
        sim = self.scenario.sim
        t = np.asarray(idx * sim.substeps * sim.dt, dtype=np.float64)
        state = self.state_layout.build(
            st.x, st.w, st.u, self._y_ref[idx], self._yd_ref[idx], t, self._state_bounds
        )
        b, n = pin.shape[0], pin.shape[1]
        full = np.broadcast_to(state[:, None, :], (b, n, state.shape[1]))
        return np.concatenate([pin, full], axis=2)

    def _start(self) -> None:
        cfg = self.config
        b = cfg.num_envs
        seeds = [cfg.seed_offset + cfg.seed + i for i in range(b)]
        raw = self.stepper.reset(seeds)
        self._u_last = np.array(self.stepper.u, dtype=np.float64)
        self._k = np.zeros(b, dtype=np.int64)
        self._limit = np.full(b, self.episode_steps, dtype=np.int64)
        if cfg.stagger:
            self._limit = self.np_rng.integers(1, self.episode_steps + 1, size=b)
        self._pin = self.binding.build(raw)
        self._cin = self._critic_input(self._pin)
        self._started = True

    def _value(self, cin: np.ndarray) -> torch.Tensor:
        # no_grad here: the helper thread does not inherit the caller's grad mode
        with torch.no_grad():
            x = torch.from_numpy(np.ascontiguousarray(cin, dtype=np.float32))
            return self._value_t(x)

    def _refresh_critic_scales(self) -> None:
        norm = self.config.input_norm
        if norm == "none":
            return
        loc, scale = self.critic_stats.mean.copy(), self.critic_stats.scale()
        if norm == "fixed":
            p = self.policy_input.size
            loc[:p], scale[:p] = 0.0, self._fixed_scale
            self.actor.set_input_scales(
                np.zeros(p), self._fixed_scale, self._critic_symlog[:p].numpy()
            )
        else:
            self.actor.set_input_scales(self.input_stats.mean, self.input_stats.scale())
        self._critic_loc = torch.as_tensor(loc, dtype=torch.float32)
        self._critic_scale = torch.as_tensor(scale, dtype=torch.float32)

    # ------------------------------------------------------------ rollout
    def collect(self) -> dict[str, torch.Tensor]:
        """One rollout of ``n_steps`` steps of every copy (no gradients)."""
        if not self._started:
            self._start()
        cfg = self.config
        t_len, m = cfg.n_steps, cfg.num_envs * self.n_agents
        p, a = self.policy_input.size, self.action_dim
        caps = cfg.caps_temporal > 0
        buf = {
            "obs": torch.zeros(t_len, m, p),
            "next_obs": torch.zeros(t_len if caps else 0, m, p),
            "cin": torch.zeros(t_len, m, self.critic_dim),
            "act": torch.zeros(t_len, m, a),
            "logp": torch.zeros(t_len, m),
            "value": torch.zeros(t_len, m),
            "next_value": torch.zeros(t_len, m),
            "reward": torch.zeros(t_len, m),
            "done": torch.zeros(t_len, m, dtype=torch.bool),
            "term": torch.zeros(t_len, m, dtype=torch.bool),
            "weight": torch.ones(t_len, m),
        }
        env_dt = self.scenario.sim.env_dt
        n = self.n_agents
        with torch.no_grad():
            std = torch.exp(self.actor.log_std)
            obs_t = torch.from_numpy(self._pin.reshape(m, p))
            # values are only stored: on the helper thread, if any (train.learn.halves)
            value = self._halves.submit(self._value, self._cin.reshape(m, -1))
            values, next_values = [], []
            for t in range(t_len):
                mean = self.actor(obs_t)
                act = mean + std * torch.randn(mean.shape, generator=self.gen)
                buf["obs"][t] = obs_t
                buf["cin"][t] = torch.from_numpy(self._cin.reshape(m, -1))
                buf["act"][t] = act
                buf["logp"][t] = gaussian_logp(act, mean, self.actor.log_std)
                values.append(value)
                if cfg.mask_seconds > 0:
                    early = np.repeat(self._k * env_dt < cfg.mask_seconds, n)
                    buf["weight"][t] = torch.from_numpy(~early).float()
                env_act = np.clip(act.numpy().reshape(cfg.num_envs, n, a), -1.0, 1.0)
                raw, env_rew, diverged = self.stepper.step(env_act)
                self._k += 1
                rew = self._reward(env_rew, raw)
                if self._tv_w.any():
                    u_now = np.array(self.stepper.u, dtype=np.float64)
                    rew = rew - self._tv_w * np.abs(u_now - self._u_last)
                    self._u_last = u_now
                diverged = np.asarray(diverged, dtype=bool)
                if diverged.any():
                    rew[diverged] = self._penalty
                ended = diverged | (self._k >= self._limit)
                rew = self._scale_reward(rew, ended)
                pin = self.binding.build(raw)
                cin = self._critic_input(pin)
                next_obs = torch.from_numpy(pin.reshape(m, p))
                next_value = self._halves.submit(self._value, cin.reshape(m, -1))
                next_values.append(next_value)
                if caps:
                    buf["next_obs"][t] = next_obs
                buf["reward"][t] = torch.from_numpy(rew.reshape(m)).float()
                buf["done"][t] = torch.from_numpy(np.repeat(ended, n))
                buf["term"][t] = torch.from_numpy(np.repeat(diverged, n))
                if ended.any():
                    idx = np.flatnonzero(ended)
                    raw = self.stepper.reset(None, idx.tolist())
                    self._u_last[idx] = np.asarray(self.stepper.u)[idx]
                    self._k[idx] = 0
                    self._limit[idx] = self.episode_steps
                    pin = self.binding.build(raw)
                    cin = self._critic_input(pin)
                    next_obs = torch.from_numpy(pin.reshape(m, p))
                    value = self._halves.submit(self._value, cin.reshape(m, -1))
                else:
                    value = next_value
                self._pin, self._cin, obs_t = pin, cin, next_obs
            for t in range(t_len):
                buf["value"][t] = values[t].result()
                buf["next_value"][t] = next_values[t].result()
        self.env_steps += t_len * cfg.num_envs
        self.agent_steps += t_len * m
        return buf

    def _scale_reward(self, rew: np.ndarray, ended: np.ndarray) -> np.ndarray:
        if not self.config.reward_norm:
            return rew
        self._ret = self._ret * self.config.gamma + rew
        self.ret_stats.update(self._ret.reshape(-1, 1))
        self._ret[ended] = 0.0
        return rew / float(np.sqrt(self.ret_stats.var[0] + VAR_EPS))

    # ------------------------------------------------------------ update
    def warm_up(self) -> None:
        """Input statistics from one rollout of the initial policy (not learned
        from): the starting point of ``running``, the final ones of ``warmup``."""
        if self.config.input_norm == "none":
            return
        batch = self.collect()
        self.input_stats.update(
            batch["obs"].reshape(-1, self.policy_input.size).numpy()
        )
        self.critic_stats.update(batch["cin"].reshape(-1, self.critic_dim).numpy())
        self._refresh_critic_scales()

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        """PPO epochs on one rollout; returns mean losses, the approximate KL
        divergence from the rollout policy and the clipped fraction."""
        cfg = self.config
        adv, target = gae(
            batch["reward"],
            batch["value"],
            batch["next_value"],
            batch["done"],
            batch["term"],
            cfg.gamma,
            cfg.gae_lambda,
        )
        flat = {k: v.reshape(-1, *v.shape[2:]) for k, v in batch.items() if v.numel()}
        adv_f, target_f = adv.reshape(-1), target.reshape(-1)
        total = adv_f.shape[0]
        size = max(1, total // cfg.minibatches)
        log: dict[str, float] = {
            "policy": 0.0,
            "value": 0.0,
            "caps": 0.0,
            "kl": 0.0,
            "clip_fraction": 0.0,
        }
        count = 0
        params = [q for g in self.optimizer.param_groups for q in g["params"]]

        def actor_half(idx: torch.Tensor) -> tuple[float, float, float, float]:
            # the policy terms of the loss and their gradients (actor parameters)
            mean = self.actor(rows(flat["obs"], idx))
            logp = gaussian_logp(rows(flat["act"], idx), mean, self.actor.log_std)
            a = rows(adv_f, idx)
            a = (a - a.mean()) / (a.std() + 1e-8)
            pl = ppo_loss(
                logp,
                rows(flat["logp"], idx),
                a,
                rows(flat["weight"], idx),
                cfg.clip_range,
            )
            ent = (self.actor.log_std + 0.5 * math.log(2 * math.pi * math.e)).sum()
            loss = pl - cfg.ent_coef * ent
            caps = torch.zeros(())
            if cfg.caps_temporal > 0:
                nxt = self.actor(rows(flat["next_obs"], idx))
                cont = (~rows(flat["done"], idx)).float()[:, None]
                caps = (((nxt - mean) ** 2) * cont).sum(-1).mean()
                loss = loss + cfg.caps_temporal * caps
            loss.backward()
            with torch.no_grad():  # diagnostics: approximate KL, clipped fraction
                log_ratio = logp - rows(flat["logp"], idx)
                kl = float(((log_ratio.exp() - 1) - log_ratio).mean())
                clip = float(
                    ((log_ratio.exp() - 1).abs() > cfg.clip_range).float().mean()
                )
            return pl.item(), caps.item(), kl, clip

        def critic_half(idx: torch.Tensor) -> float:
            # the value term and its gradients (critic parameters only)
            v = self._value_t(rows(flat["cin"], idx))
            vl = ((v - rows(target_f, idx)) ** 2).mean()
            (cfg.vf_coef * vl).backward()
            return vl.item()

        for _ in range(cfg.epochs):
            perm = torch.randperm(total, generator=self.gen)
            for start in range(0, total - size + 1, size):
                idx = perm[start : start + size]
                self.optimizer.zero_grad(set_to_none=True)
                (pl, caps, kl, clip), vl = self._halves.run(
                    actor_half, critic_half, idx
                )
                torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
                self.optimizer.step()
                log["policy"] += pl
                log["value"] += vl
                log["caps"] += caps
                log["kl"] += kl
                log["clip_fraction"] += clip
                count += 1
        if cfg.input_norm == "running":
            self.input_stats.update(flat["obs"].numpy())
            self.critic_stats.update(flat["cin"].numpy())
            self._refresh_critic_scales()
        self.iterations += 1
        return {k: v / max(count, 1) for k, v in log.items()}

    def _value_t(self, cin: torch.Tensor) -> torch.Tensor:
        z = (cin - self._critic_loc) / self._critic_scale
        z = torch.where(self._critic_symlog, torch.sign(z) * torch.log1p(z.abs()), z)
        return self.critic(torch.clamp(z, -10.0, 10.0)).squeeze(-1)

    def iterate(self) -> dict[str, float]:
        """One rollout and its update."""
        if not self._started and self.config.input_norm != "none":
            self.warm_up()
        return self.update(self.collect())

    # ------------------------------------------------------------ the policy
    def policy(self, info: dict[str, Any] | None = None) -> TorchPolicy:
        """The current deterministic actor as a bench-ready bundle object."""
        cfg = self.config
        train_config = cfg.to_dict()
        train_config["period"] = self.scenario.sim.substeps
        return TorchPolicy.from_actor(
            self.actor,
            kind=cfg.kind,
            scenario=cfg.scenario,
            policy_input=self.policy_input,
            options=cfg.options,
            train_config=train_config,
            info=dict(info or {}),
        )


# ------------------------------------------------------------------ validation
def validate(
    policy: TorchPolicy, seeds: Sequence[int], seconds: float, x0_std: float
) -> dict[str, Any]:
    """Bench metrics of ``policy`` (plant-rate rollout, second-half window).

    Returns
    -------
    dict
        ``rms`` (per agent, mean over seeds, NaN if every seed diverged),
        ``rms_mean``, ``u_tv`` (per agent), ``diverged`` (count).
    """
    from train.bench.scoring import bench_scenario, evaluate

    ro = rollout_learned(policy, policy.scenario, seeds, seconds, x0_std)
    scn = bench_scenario(policy.scenario, seconds, x0_std)
    per = evaluate(scn, ro, metrics.default_window(np.array([0.0, seconds])))
    finite = np.isfinite(per["rms"]).any()
    rms = np.nanmean(per["rms"], axis=0) if finite else np.full(scn.size, np.nan)
    tv = np.nanmean(per["u_tv"], axis=0) if finite else np.full(scn.size, np.nan)
    return {
        "rms": [float(v) for v in rms],
        "rms_mean": float(np.mean(rms)),
        "u_tv": [float(v) for v in tv],
        "diverged": int(ro.diverged.sum()),
    }


@dataclass
class TrainResult:
    """What :func:`train` returns."""

    policy: TorchPolicy
    best: TorchPolicy
    history: list[dict[str, Any]]
    agent_steps: int
    wall_s: float


def train(
    config: BatchedPPOConfig,
    out: str | Path | None = None,
    log: Callable[[str], None] | None = None,
) -> TrainResult:
    """Train for ``config.total_steps`` agent-steps; select on the validation seeds.

    The policy is validated before the first update, every ``eval_every``
    iterations and after the last; the one with the lowest finite
    :func:`~train.learn.batched_config.selection_score` (by default the mean RMS;
    a validation with a diverged seed is never selected) is ``best`` (saved to
    ``out/best`` with ``out/last``, and every validation to ``out/history.json``,
    if ``out`` is given).
    """
    cfg = config
    start = time.perf_counter()
    trainer = BatchedPPO(cfg)
    per_iter = cfg.n_steps * cfg.num_envs * trainer.n_agents
    n_iter = -(-cfg.total_steps // per_iter)
    history: list[dict[str, Any]] = []
    best: tuple[float, TorchPolicy] | None = None

    def check() -> None:
        nonlocal best
        pol = trainer.policy()
        res = validate(pol, cfg.eval_seeds, cfg.eval_seconds, cfg.x0_std)
        res["agent_steps"] = trainer.agent_steps
        res["wall_s"] = time.perf_counter() - start
        history.append(res)
        if log is not None:
            log(
                f"agent-steps {trainer.agent_steps}: validation RMS "
                f"{res['rms_mean']:.4g} ({res['diverged']} diverged)"
            )
        res["score"] = score = selection_score(cfg, res)
        if math.isfinite(score) and (best is None or score < best[0]):
            best = (score, pol)

    check()
    for k in range(1, n_iter + 1):
        trainer.iterate()
        if cfg.eval_every and k % cfg.eval_every == 0 and k < n_iter:
            check()
    check()
    wall = time.perf_counter() - start
    info = {"agent_steps": trainer.agent_steps, "wall_s": wall}
    last = trainer.policy(info)
    chosen = last if best is None else best[1]
    chosen.info.update(info)
    if out is not None:
        import json

        root = Path(out)
        last.save(root / "last")
        chosen.save(root / "best")
        (root / HISTORY_FILE).write_text(json.dumps(history, indent=1) + "\n")
    return TrainResult(
        policy=last,
        best=chosen,
        history=history,
        agent_steps=trainer.agent_steps,
        wall_s=wall,
    )
