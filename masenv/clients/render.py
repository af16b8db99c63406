"""Rendering of the PettingZoo env: outputs vs leader and the graph.

The left panel shows every follower output :math:`y_j(t)` against the leader
:math:`y_r(t)` over the episode so far; the right panel the communication graph:
followers on a circle with a directed arrow k -> j for every edge
(``adjacency[j][k] > 0``) and the leader ``L`` in the centre with arrows to the
pinned followers.

matplotlib (the ``plot`` extra) is imported lazily, when the first frame is drawn.
``rgb_array`` draws on an off-screen Agg canvas (no pyplot, no window); ``human``
opens a pyplot figure and updates it in place (with a non-interactive backend such
as Agg it only draws, it never blocks). The figure is created once per renderer and
only the line data change between frames.

History rows are ``[t, y_r, y_1..y_N, u_1..u_N, w_1..w_N]`` (see
``ConsensusEnv._snapshot``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from masenv.simulator.config import Scenario
from masenv.simulator.leader import LeaderParams, leader_eval

__all__ = [
    "RENDER_MODES",
    "EpisodeFrames",
    "Renderer",
    "close_renderer",
    "render_frame",
    "snapshot",
]

#: Modes :func:`render_frame` accepts.
RENDER_MODES: tuple[str, ...] = ("rgb_array", "human")
#: Figure size (inches) and resolution: 800 x 320 pixels.
FIGSIZE = (10.0, 4.0)
DPI = 80
#: Followers with a legend entry at most (larger graphs get no legend).
MAX_LEGEND = 10
#: Node radius of the graph panel in data units (followers on the unit circle).
NODE_RADIUS = 0.11
#: Relative margin added around the plotted y range.
Y_MARGIN = 0.08


@dataclass(slots=True)
class Renderer:
    """Figure state reused across frames of one environment.

    Attributes
    ----------
    mode : str
        ``rgb_array`` or ``human``.
    fig : matplotlib.figure.Figure
        The figure (created once).
    ax_out : matplotlib.axes.Axes
        Left panel (outputs vs leader).
    leader_line : matplotlib.lines.Line2D
        Line of y_r.
    follower_lines : list of matplotlib.lines.Line2D
        One line per follower.
    n_agents : int
        Number of followers N.
    interactive : bool
        Whether the canvas belongs to an interactive (windowed) backend.
    """

    mode: str
    fig: Any
    ax_out: Any
    leader_line: Any
    follower_lines: list[Any] = field(default_factory=list)
    n_agents: int = 0
    interactive: bool = False


def snapshot(
    t: float, y_ref: float, y: np.ndarray, u: np.ndarray, w: np.ndarray
) -> np.ndarray:
    """One history row ``[t, y_r, y_1..y_N, u_1..u_N, w_1..w_N]``."""
    return np.concatenate([[t, y_ref], y, u, w])


def _node_positions(n: int) -> np.ndarray:
    """Followers on the unit circle, follower_0 at the top, counter-clockwise."""
    ang = math.pi / 2 + 2 * math.pi * np.arange(n) / n
    return np.column_stack([np.cos(ang), np.sin(ang)])


def _xy(p: np.ndarray) -> tuple[float, float]:
    return float(p[0]), float(p[1])


def _draw_graph(ax: Any, scenario: Scenario) -> None:
    from matplotlib.patches import Circle, FancyArrowPatch

    adj = np.asarray(scenario.graph.adjacency, dtype=np.float64)
    pin = np.asarray(scenario.graph.pinning, dtype=np.float64)
    n = adj.shape[0]
    pos = _node_positions(n)
    leader = np.zeros(2)
    radius = NODE_RADIUS if n <= 12 else max(0.02, 1.2 / n)

    def edge(p: np.ndarray, q: np.ndarray, colour: str, rad: float) -> None:
        d = q - p
        length = float(np.hypot(*d))
        if length == 0.0:
            return
        off = d / length * radius
        ax.add_patch(
            FancyArrowPatch(
                _xy(p + off),
                _xy(q - off),
                connectionstyle=f"arc3,rad={rad}",
                arrowstyle="-|>",
                mutation_scale=10.0,
                lw=0.9,
                color=colour,
            )
        )

    for j in range(n):
        for k in range(n):
            if adj[j, k] > 0:  # k -> j: j receives from k
                edge(pos[k], pos[j], "0.25", 0.18)
        if pin[j] > 0:
            edge(leader, pos[j], "black", 0.0)
    for j in range(n):
        ax.add_patch(Circle(_xy(pos[j]), radius, color=f"C{j % 10}", zorder=3))
        if n <= 20:
            ax.text(*pos[j], str(j), ha="center", va="center", color="white", zorder=4)
    ax.add_patch(Circle(_xy(leader), radius, color="black", zorder=3))
    ax.text(*leader, "L", ha="center", va="center", color="white", zorder=4)
    lim = 1.0 + 2 * radius
    ax.set(xlim=(-lim, lim), ylim=(-lim, lim), aspect="equal")
    ax.set_axis_off()
    ax.set_title("graph: k -> j, leader L -> pinned", fontsize="small")


def _new_renderer(scenario: Scenario, mode: str) -> Renderer:
    if mode == "human":
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=FIGSIZE, dpi=DPI)
    else:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=FIGSIZE, dpi=DPI)
        FigureCanvasAgg(fig)
    grid = fig.add_gridspec(1, 2, width_ratios=(2.2, 1.0))
    ax_out = fig.add_subplot(grid[0, 0])
    ax_graph = fig.add_subplot(grid[0, 1])
    n = scenario.size
    (leader_line,) = ax_out.plot(
        [], [], color="black", ls="--", lw=2.0, label="leader $y_r$"
    )
    lines = [
        ax_out.plot([], [], color=f"C{j % 10}", lw=1.2, label=f"follower_{j}")[0]
        for j in range(n)
    ]
    ax_out.set(xlabel="t (s)", ylabel="y", title=f"outputs vs leader: {scenario.name}")
    ax_out.grid(True, lw=0.3)
    if n <= MAX_LEGEND:
        ax_out.legend(fontsize="x-small", loc="upper right")
    _draw_graph(ax_graph, scenario)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.14, top=0.9, wspace=0.1)
    interactive = getattr(fig.canvas, "required_interactive_framework", None)
    renderer = Renderer(
        mode=mode,
        fig=fig,
        ax_out=ax_out,
        leader_line=leader_line,
        follower_lines=lines,
        n_agents=n,
        interactive=interactive is not None,
    )
    if mode == "human" and renderer.interactive:
        import matplotlib.pyplot as plt

        plt.show(block=False)
    return renderer


def _update(renderer: Renderer, history: np.ndarray, horizon: float) -> None:
    n = renderer.n_agents
    hist = np.asarray(history, dtype=np.float64)
    if hist.ndim != 2 or hist.shape[0] == 0:
        hist = np.zeros((0, 2 + 3 * n))
    if hist.shape[1] != 2 + 3 * n:
        raise ValueError(
            f"history rows must have 2 + 3N = {2 + 3 * n} entries, got {hist.shape[1]}"
        )
    t, y_r, ys = hist[:, 0], hist[:, 1], hist[:, 2 : 2 + n]
    renderer.leader_line.set_data(t, y_r)
    for j, line in enumerate(renderer.follower_lines):
        line.set_data(t, ys[:, j])
    ax = renderer.ax_out
    t_end = float(t[-1]) if t.size else 0.0
    ax.set_xlim(0.0, max(t_end, min(horizon, 1.0), 1e-3))
    finite = hist[:, 1 : 2 + n]
    finite = finite[np.isfinite(finite)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (-1, 1)
    pad = max(Y_MARGIN * (hi - lo), 0.1)
    ax.set_ylim(lo - pad, hi + pad)


def render_frame(
    scenario: Scenario, history: np.ndarray, mode: str, renderer: Renderer | None
) -> tuple[np.ndarray | None, Renderer]:
    """Draw one frame of outputs vs leader and the graph.

    Parameters
    ----------
    scenario : Scenario
        Scenario of the environment (graph, names, horizon).
    history : ndarray, shape (T, 2 + 3N)
        Rows ``[t, y_r, y_1..y_N, u_1..u_N, w_1..w_N]``; an empty array draws empty
        axes.
    mode : {"rgb_array", "human"}
        Off-screen image or window.
    renderer : Renderer or None
        The object returned by the previous call (``None`` creates the figure).

    Returns
    -------
    frame : ndarray of uint8, shape (H, W, 3), or None
        The image for ``rgb_array``; ``None`` for ``human``.
    renderer : Renderer
        Pass it to the next call and finally to :func:`close_renderer`.

    Raises
    ------
    ValueError
        Unknown mode or history rows of the wrong length.
    """
    if mode not in RENDER_MODES:
        raise ValueError(f"render mode {mode!r} not in {RENDER_MODES}")
    if renderer is None or renderer.mode != mode:
        if renderer is not None:
            close_renderer(renderer)
        renderer = _new_renderer(scenario, mode)
    _update(renderer, history, scenario.sim.horizon)
    canvas = renderer.fig.canvas
    if mode == "rgb_array":
        canvas.draw()
        frame = np.asarray(canvas.buffer_rgba())[:, :, :3].copy()
        return frame, renderer
    if renderer.interactive:
        canvas.draw_idle()
        canvas.flush_events()
    else:
        canvas.draw()
    return None, renderer


def close_renderer(renderer: Renderer) -> None:
    """Release a renderer's figure (closes the window of ``human`` mode)."""
    if renderer.mode == "human":
        import matplotlib.pyplot as plt

        plt.close(renderer.fig)
    renderer.follower_lines.clear()


class EpisodeFrames:
    """The history of the current episode of a single-env view and its renderer.

    Both env views (:class:`masenv.clients.pettingzoo_env.ConsensusEnv`,
    :class:`masenv.clients.gymnasium_env.CentralizedEnv`) keep one: :meth:`start` at
    reset and
    :meth:`add` after every step record a :func:`snapshot` of a stepper with one env
    (its ``t``, ``x``, ``u``, ``w``), :meth:`frame` draws them, :meth:`close`
    releases the figure.
    """

    def __init__(self, scenario: Scenario, mode: str, leader: LeaderParams) -> None:
        if mode not in RENDER_MODES:
            raise ValueError(f"render mode {mode!r} not in {RENDER_MODES}")
        self.scenario = scenario
        self.mode = mode
        self.leader = leader
        self.rows: list[np.ndarray] = []
        self.renderer: Renderer | None = None

    def _row(self, stepper: Any) -> np.ndarray:
        t = float(stepper.t[0])
        y_r = leader_eval(*self.leader, t)[0]
        return snapshot(t, y_r, stepper.x[0, :, 0], stepper.u[0], stepper.w[0])

    def start(self, stepper: Any) -> None:
        """Begin a new episode's history at the stepper's current state."""
        self.rows = [self._row(stepper)]

    def add(self, stepper: Any) -> None:
        """Append the stepper's current state."""
        self.rows.append(self._row(stepper))

    def frame(self) -> np.ndarray | None:
        """Draw the history (an RGB frame for ``rgb_array``, None for ``human``)."""
        frame, self.renderer = render_frame(
            self.scenario, np.asarray(self.rows), self.mode, self.renderer
        )
        return frame

    def close(self) -> None:
        """Release the figure, if any."""
        if self.renderer is not None:
            close_renderer(self.renderer)
            self.renderer = None
