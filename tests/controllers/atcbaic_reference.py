"""Plain-Python reference of the ATCBAIC tick (docs/model.md §8, §9.1-§9.3).

Written from the equations of docs/model.md §8, independently of the numba kernel in
``controllers.atcbaic``: one object per agent, Python floats and lists, histories as
growing lists, the inverse composed by hand. Slow, but easy to read against the
paper's (T1.1)-(T1.17). The kernel must reproduce it to rounding error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controllers.atcbaic import AtcbaicParams
from controllers.inverse import pi_inverse_params
from masenv.simulator.config import NominalAgent
from masenv.simulator.layout import ObsLayout


def gauss(r2: float) -> float:
    return math.exp(-r2)


@dataclass
class RefAgent:
    """One follower's controller, evaluated with plain floats."""

    nominal: NominalAgent
    p: AtcbaicParams
    dt: float
    u_max: float
    scale: float
    layout: ObsLayout
    n: int = 0
    x_hat: list[float] = field(default_factory=list)
    vs: dict[int, float] = field(default_factory=dict)  # varsigma_i, i = 2..n
    q: dict[int, float] = field(default_factory=dict)  # q_i, i = 1..n
    theta: dict[int, list[float]] = field(default_factory=dict)
    theta_L: dict[int, list[float]] = field(default_factory=dict)  # per slot
    hist: list[list[float]] = field(default_factory=list)  # rows (y, x2, ..., xn)
    hist_L: dict[int, list[float]] = field(default_factory=dict)
    ticks: int = 0

    def __post_init__(self) -> None:
        self.n = self.nominal.order
        self.x_hat = [0.0] * self.n
        self.q = dict.fromkeys(range(1, self.n + 1), 0.0)
        lags = self.p.regressor_lags
        banks = max(1, len(lags))
        m = self.p.rbf_nodes
        self.theta = {i: [0.0] * (m * banks) for i in range(1, self.n + 1)}
        g = len(self.p.grid_y) * len(self.p.grid_v)
        self.theta_L = {s: [0.0] * g for s in range(self.layout.max_in_degree)}
        self.q0 = 1.0 / self.nominal.gain
        self.q_hat = self.q0
        self.k = [
            math.comb(self.n, i) * self.p.observer_bandwidth**i
            for i in range(1, self.n + 1)
        ]
        self.centres = list(np.linspace(-self.p.rbf_span, self.p.rbf_span, m))
        if m == 1:
            self.centres = [0.0]
        act = self.nominal.actuator
        self.inv_kind = act.kind if self.p.backlash_compensation else "none"
        self.w_hat = act.w0
        self.u_prev = 0.0
        if self.inv_kind == "pi":
            p0h, ph, rh = pi_inverse_params(
                act.pi_p0, act.pi_weights, act.pi_thresholds, self.p.pi_eps_factor
            )
            self.pi = (p0h, list(ph), list(rh))
            self.pi_z = [0.0] * len(ph)
        self.log: dict[str, float] = {}

    # ------------------------------------------------------------------ helpers
    def lagged(self, row: int, seconds: float) -> float:
        d = round(seconds / self.dt)
        idx = len(self.hist) - 1 - d
        return self.hist[max(idx, 0)][row]

    def own_regressor(self, i: int, z_now: list[float]) -> list[float]:
        """psi_{j,i}: one bank per lag on [x_bar_i(t), x_bar_i(t - lag)]."""
        b2 = self.p.rbf_width**2
        out: list[float] = []
        lags = self.p.regressor_lags
        for lag in lags or (None,):
            z = list(z_now[:i])
            if lag is not None:
                z += [self.lagged(r, lag) for r in range(i)]
            out += [gauss(sum((zz - c) ** 2 for zz in z) / b2) for c in self.centres]
        return out

    def grid(self, a: float, y: float, v: float) -> list[float]:
        wy2, wv2 = self.p.grid_width_y**2, self.p.grid_width_v**2
        return [
            a * gauss((y - cy) ** 2 / wy2 + (v - cv) ** 2 / wv2)
            for cy in self.p.grid_y
            for cv in self.p.grid_v
        ]

    def inverse(self, u_d: float) -> float:
        act = self.nominal.actuator
        if self.inv_kind == "backlash":
            m, br, bl = act.slope, act.gap_right, act.gap_left
            if u_d > self.w_hat + self.p.eps_inv:
                u = u_d / m + br
            elif u_d < self.w_hat - self.p.eps_inv:
                u = u_d / m + bl
            else:
                u = self.u_prev
            u = float(np.clip(u, -self.u_max, self.u_max))
            lo, hi = m * (u - br), m * (u - bl)
            self.w_hat = min(max(self.w_hat, lo), hi)  # backlash as a clip
        elif self.inv_kind == "pi":
            p0h, ph, rh = self.pi
            u = act.pi_center + p0h * u_d
            for s in range(len(ph)):
                self.pi_z[s] = min(max(u_d - rh[s], self.pi_z[s]), u_d + rh[s])
                u += ph[s] * self.pi_z[s]
            u = float(np.clip(u, -self.u_max, self.u_max))
        elif self.inv_kind == "hysteresis":
            u = float(np.clip(u_d / act.hyst_c, -self.u_max, self.u_max))
        else:
            u = float(np.clip(u_d, -self.u_max, self.u_max))
        self.u_prev = u
        return u

    # --------------------------------------------------------------------- tick
    # the reference is one literal tick, written apart from the kernel's stages
    def tick(self, o: np.ndarray) -> list[float]:  # noqa: C901
        p, n, lay, dt = self.p, self.n, self.layout, self.dt
        first = self.ticks == 0
        y = float(o[lay.Y])
        b_pin = float(o[lay.LEADER_WEIGHT])
        y_r, yd_r = float(o[lay.Y_REF]), float(o[lay.YD_REF])
        if first and p.observer_init == "measured":
            self.x_hat[0] = y
        self.hist.append([y, *self.x_hat[1:n]])

        md = lay.message_dim
        use_est = p.consensus_signal == "estimate" or (
            p.consensus_signal == "auto" and md >= 1
        )
        H, sum_a_yk, F = b_pin, 0.0, 0.0
        psi_L: dict[int, list[float]] = {}
        for s in range(lay.max_in_degree):
            i0 = lay.neighbour(s)
            a = float(o[i0])
            if a <= 0:
                continue
            H += a
            y_k = float(o[i0 + 1])
            yh_k = float(o[i0 + 2]) * self.scale if use_est and o[i0 + 2] != 0 else y_k
            sum_a_yk += a * yh_k
            if p.neighbour == "broadcast":
                F += -a * float(o[i0 + 3]) * self.scale
            else:
                h = self.hist_L.setdefault(s, [])
                h.append(y_k)
                d = round(p.neighbour_lag / dt)
                y_old = h[max(len(h) - 1 - d, 0)]
                psi_L[s] = self.grid(a, y_k, (y_k - y_old) / (d * dt))
                F += sum(w * g for w, g in zip(self.theta_L[s], psi_L[s], strict=True))

        y_t = y - self.x_hat[0]
        z_now = [y, *self.x_hat[1:n]]
        psi = {i: self.own_regressor(i, z_now) for i in range(1, n + 1)}
        nn = {
            i: sum(w * g for w, g in zip(self.theta[i], psi[i], strict=True))
            for i in range(1, n + 1)
        }

        def kappa(i: int) -> float:
            if not p.lk_damping:
                return 0.0
            coef = p.lk_rho_bar**2 / (2 * p.lk_eps * (1 - p.lk_tau_dot_max))
            s = sum(1 + self.x_hat[m] ** 2 for m in range(i))
            return min(p.lk_kappa_max, (n - i + 1) / 2 + coef * s)

        # (T1.1), (T1.6)
        nu = {1: H * self.x_hat[0] - sum_a_yk - b_pin * y_r}
        inv_h = 1 / H if H > 0 else 0.0
        alpha = {
            1: inv_h * (b_pin * yd_r - F - (p.c + kappa(1)) * nu[1])
            - nn[1]
            - self.k[0] * y_t
        }
        vs_dot = {}
        for i in range(2, n + 1):
            if first:
                self.vs[i] = alpha[i - 1]  # (T1.5) initial condition
            vs_dot[i] = (alpha[i - 1] - self.vs[i]) / p.iota
            nu[i] = self.x_hat[i - 1] - self.vs[i]  # (T1.2)
            # (T1.10) / (T1.14)
            alpha[i] = (
                -(p.c + kappa(i)) * nu[i]
                - nn[i]
                - self.k[i - 1] * y_t
                + vs_dot[i]
                - nu[i - 1]
            )
        u_rho = alpha[n]
        if p.compensation:  # (T1.3), (T1.4)
            eta = {i: nu[i] - (H if i == 1 else 1.0) * self.q[i] for i in nu}
        else:
            eta = dict(nu)
        u_d = self.q_hat * u_rho  # (T1.13)
        u = self.inverse(u_d)
        yd_hat = (self.x_hat[1] if n > 1 else u_rho) + nn[1] + self.k[0] * y_t
        self.log = {"u_rho": u_rho, "u_d": u_d, "u": u, "y_tilde": y_t, "H": H}

        # ---- Euler updates with old values
        for i in range(1, n + 1):  # (T1.7), (T1.11), (T1.15)
            self.theta[i] = [
                w + dt * p.lr * (eta[i] * g - p.sigma * w)
                for w, g in zip(self.theta[i], psi[i], strict=True)
            ]
        if p.neighbour == "nn" and H > 0:  # (T1.8)
            for s, g_s in psi_L.items():
                self.theta_L[s] = [
                    w + dt * (p.lr_L / H) * (eta[1] * g - p.sigma_L * w)
                    for w, g in zip(self.theta_L[s], g_s, strict=True)
                ]
        if p.q_hat_safeguards:  # (T1.16)
            target, lo, hi = self.q0, p.q_hat_lower * self.q0, p.q_hat_upper * self.q0
        else:
            target, lo, hi = 0.0, -math.inf, math.inf
        q_new = self.q_hat + dt * p.lr_rho * (
            -eta[n] * u_rho - p.sigma_rho * (self.q_hat - target)
        )
        self.q_hat = min(max(q_new, lo), hi)
        if p.compensation:  # (T1.9), (T1.12), (T1.17)
            old = dict(self.q)

            def big_q(i: int) -> float:
                return H * old[1] if i == 1 else old[i]

            for i in range(1, n + 1):
                rate = -p.c * old[i]
                if i < n:
                    rate += old[i + 1] + (self.vs[i + 1] - alpha[i])
                if i > 1:
                    rate -= big_q(i - 1)
                self.q[i] = old[i] + dt * rate
        old_x = list(self.x_hat)
        for i in range(1, n + 1):
            drive = old_x[i] if i < n else u_rho
            self.x_hat[i - 1] = old_x[i - 1] + dt * (
                drive + nn[i] + self.k[i - 1] * y_t
            )
        for i in range(2, n + 1):
            self.vs[i] += dt * vs_dot[i]
        self.ticks += 1

        act = [u / self.u_max] + [0.0] * md
        if md >= 1:
            act[1] = float(np.clip(old_x[0] / self.scale, -1, 1))
        if md >= 2:
            act[2] = float(np.clip(yd_hat / self.scale, -1, 1))
        return act
