"""``render()`` of the ParallelEnv and AEC env (masenv.clients.render)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

import masenv
from masenv import scenarios
from masenv.clients.render import close_renderer, render_frame

matplotlib = pytest.importorskip("matplotlib")

STEPS = 5
#: pettingzoo.test imports a deprecated module shim on first use
OLD_API_WARNING = "ignore:The old environment creation API:DeprecationWarning"


@pytest.fixture(autouse=True)
def _agg_backend() -> None:
    # human mode must never open a window in tests: force the non-interactive Agg
    # backend (also what .ci/run sets through MPLBACKEND)
    matplotlib.use("Agg", force=True)


def _zero_actions(env: masenv.ConsensusEnv) -> dict[str, np.ndarray]:
    return {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}


def test_rgb_array_frame_is_a_nonconstant_uint8_image() -> None:
    env = masenv.parallel_env("default", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(STEPS):
        env.step(_zero_actions(env))
    frame = env.render()
    assert isinstance(frame, np.ndarray)
    assert frame.dtype == np.uint8
    assert frame.ndim == 3
    assert frame.shape[2] == 3
    assert frame.shape[0] > 100
    assert frame.shape[1] > 100
    assert frame.min() < frame.max()
    # more than a background and one colour: lines, nodes, arrows, text
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 20
    env.close()


def test_renderer_is_reused_and_frames_change_with_history() -> None:
    env = masenv.parallel_env("default", render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    renderer = env._renderer
    for _ in range(50):
        env.step(_zero_actions(env))
    second = env.render()
    assert env._renderer is renderer
    assert first is not None
    assert second is not None
    assert first.shape == second.shape
    assert not np.array_equal(first, second)
    env.close()


def test_render_frame_direct_call_and_bad_history() -> None:
    scn = scenarios.get("default")
    n = scn.size
    t = np.linspace(0.0, 2.0, 11)
    hist = np.column_stack(
        [t, np.sin(0.5 * t), *[np.cos(t + j) for j in range(n)], np.zeros((11, 2 * n))]
    )
    frame, rend = render_frame(scn, hist, "rgb_array", None)
    assert frame is not None
    assert frame.dtype == np.uint8
    empty, rend2 = render_frame(scn, np.zeros((0, 2 + 3 * n)), "rgb_array", rend)
    assert rend2 is rend
    assert empty is not None
    assert empty.shape == frame.shape
    with pytest.raises(ValueError, match="2 \\+ 3N"):
        render_frame(scn, hist[:, :-1], "rgb_array", rend)
    with pytest.raises(ValueError, match="render mode"):
        render_frame(scn, hist, "ansi", rend)
    close_renderer(rend)


def test_human_mode_returns_none_and_closes_its_figure() -> None:
    import matplotlib.pyplot as plt

    env = masenv.parallel_env("default", render_mode="human")
    env.reset(seed=0)
    env.step(_zero_actions(env))
    before = set(plt.get_fignums())
    assert env.render() is None
    assert len(set(plt.get_fignums()) - before) == 1
    env.close()
    assert set(plt.get_fignums()) == before


def test_large_graph_renders() -> None:
    env = masenv.parallel_env("large-20", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(_zero_actions(env))
    frame = env.render()
    assert frame is not None
    assert frame.shape[2] == 3
    env.close()


@pytest.mark.filterwarnings(OLD_API_WARNING)
def test_pettingzoo_render_test() -> None:
    """PettingZoo's render_test on the AEC env.

    It builds the env with ``render_mode="human"`` first and renders in human mode;
    with the Agg backend forced above this draws off-screen and opens no window.
    """
    from pettingzoo.test import render_test

    render_test(masenv.env)


def test_import_masenv_does_not_import_matplotlib() -> None:
    import subprocess

    code = "import sys, masenv; print('matplotlib' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "False"
