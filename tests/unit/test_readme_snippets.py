"""Every Python snippet of the README runs (with its budgets shrunk).

A snippet that drifts from the API is a bug a user meets first. Each ```python
block is executed in a fresh namespace, in the order it appears; blocks of the same
section share a namespace (later snippets build on earlier ones, as a reader runs
them). Budgets are cut by plain substitutions (training steps, batch sizes, seeds)
so the whole file runs in CI; a block that needs an optional extra is skipped when
the extra is missing.
"""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path
from typing import Any

import pytest

README = Path(__file__).resolve().parents[2] / "README.md"

#: Budget cuts applied to every snippet (README value -> CI value).
SHRINK: tuple[tuple[str, str], ...] = (
    (".learn(100_000)", ".learn(64)"),
    (
        'PPO("MlpPolicy", venv',
        'PPO("MlpPolicy", venv, n_steps=8, batch_size=40, n_epochs=1',
    ),
    ("num_envs=1024", "num_envs=4"),
    ("range(1024)", "range(4)"),
    ("np.zeros((1024, 5, 1))", "np.zeros((4, 5, 1))"),
    ("rollout(3000", "rollout(60"),
    ("rollout(2000", "rollout(60"),
    ("seeds=tuple(range(100))", "seeds=(0, 1)"),
    ("horizon=40.0", "horizon=1.0"),
    ("while env.agents:", "for _ in range(50):\n    if not env.agents:\n        break"),
    ('{"max_steps": 500,', '{"max_steps": 20,'),
    (
        "max_n_frames=600_000,",
        "max_n_frames=400, on_policy_collected_frames_per_batch=400, "
        "on_policy_n_envs_per_worker=20, on_policy_n_minibatch_iters=1, "
        "on_policy_minibatch_size=100, evaluation=False, hidden=(16,),",
    ),
)

#: Optional modules a snippet may need (skipped without them).
OPTIONAL = ("supersuit", "torchrl", "ray", "benchmarl")


def _blocks() -> list[tuple[str, int, str]]:
    """(section heading, index, code) of every python block."""
    text = README.read_text()
    out: list[tuple[str, int, str]] = []
    section = ""
    for i, m in enumerate(
        re.finditer(r"^(#{2,3} [^\n]*)$|^```python\n(.*?)^```", text, re.M | re.S)
    ):
        if m.group(1):
            section = m.group(1).lstrip("# ").strip()
        else:
            out.append((section, i, m.group(2)))
    return out


BLOCKS = _blocks()


def test_readme_has_python_snippets() -> None:
    assert len(BLOCKS) >= 8


def _shrink(code: str) -> str:
    for old, new in SHRINK:
        code = code.replace(old, new)
    return code


@pytest.mark.parametrize("section", sorted({s for s, _, _ in BLOCKS}))
def test_readme_section_snippets_run(
    section: str, tmp_path: Path, monkeypatch: Any
) -> None:
    monkeypatch.chdir(tmp_path)  # snippets that write (out="results") stay in tmp
    namespace: dict[str, Any] = {"__name__": "__readme__"}
    for sec, _, code in BLOCKS:
        if sec != section:
            continue
        missing = [
            m
            for m in OPTIONAL
            if re.search(rf"\b(import|from) {m}\b|\b{m}_task\b", code)
            and importlib.util.find_spec(m) is None
        ]
        if missing:
            pytest.skip(f"needs {missing}")
        if '"runs/' in code:
            continue  # reads the output of a training command shown next to it
        exec(compile(_shrink(code), f"README[{section}]", "exec"), namespace)


#: Import name -> distribution of every third-party module a README snippet imports.
DISTRIBUTIONS = {
    "gymnasium": "gymnasium",
    "matplotlib": "matplotlib",
    "numpy": "numpy",
    "pettingzoo": "pettingzoo",
    "ray": "ray",
    "stable_baselines3": "stable-baselines3",
    "supersuit": "supersuit",
    "tensordict": "tensordict",
    "torch": "torch",
    "torchrl": "torchrl",
}
#: Extras a user installs; ``dev`` is the developers' set, not a user's.
USER_EXTRAS = ("rl", "plot", "clients", "ray", "peers", "benchmarl")
#: Modules of this repository.
OWN = ("masenv", "controllers", "agents", "train")


def _requirement_names(specs: list[str]) -> set[str]:
    return {re.split(r"[\[<>=!~; ]", spec, maxsplit=1)[0].lower() for spec in specs}


def test_every_snippet_import_comes_with_the_base_install_or_a_user_extra() -> None:
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((README.parent / "pyproject.toml").read_text())["project"]
    provided = _requirement_names(project["dependencies"])
    for extra in USER_EXTRAS:
        provided |= _requirement_names(project["optional-dependencies"][extra])
    imported = set()
    for _, _, code in BLOCKS:
        imported |= set(re.findall(r"^\s*(?:import|from) (\w+)", code, re.M))
    unknown = imported - set(DISTRIBUTIONS) - set(OWN) - sys.stdlib_module_names
    assert not unknown, f"add {unknown} to DISTRIBUTIONS"
    needed = {DISTRIBUTIONS[m] for m in imported if m in DISTRIBUTIONS}
    assert needed <= provided, f"only in no user extra: {needed - provided}"
