"""The architecture as a test: layers import downward only, and no file-level circle.

Floors, bottom to top (every import statement counts, the lazy ones inside
functions included, and so does a module named as a string to ``import_module``,
``__import__`` or an ``"module:attr"`` entry point)::

    masenv.simulator   configs, kernels, plant, core, metrics (numpy + numba)
    masenv.scenarios   named scenarios (configs)
    masenv.clients     one adapter per client API
    masenv             the package's public names
    controllers        scripted controllers (numpy + numba)
    agents             policies and learners
    train              commands; ``train.cli`` (the console script) alone on top

A module may import its own floor and the floors below it. Client frameworks
(gymnasium, pettingzoo, torch, ...) stay out of the simulator, the scenarios and
the controllers. Type-only imports (``if TYPE_CHECKING:``) count too: the rule is
about files, so a circle is a circle even when only the type checker walks it.
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("masenv", "controllers", "agents", "train")
#: Floors, bottom first; a module belongs to the longest prefix that names it.
FLOORS = (
    "masenv.simulator",
    "masenv.scenarios",
    "masenv.clients",
    "masenv",
    "controllers",
    "agents",
    "train",
    "train.cli",
)
#: Public aliases at the package root that re-export one lower module each.
ALIASES = {"masenv.core": "masenv.simulator", "masenv.torchrl_env": "masenv.clients"}
#: Client and learning frameworks, kept out of the numpy/numba floors.
FRAMEWORKS = {
    "gymnasium",
    "pettingzoo",
    "torch",
    "torchrl",
    "tensordict",
    "benchmarl",
    "ray",
    "stable_baselines3",
    "supersuit",
    "vmas",
    "mpe2",
    "matplotlib",
}
#: Floors that depend on numpy, numba and the standard library only.
PURE = ("masenv.simulator", "masenv.scenarios", "controllers")
#: numpy, numba and numba's own backend (llvmlite: the kernels' vector intrinsics).
PURE_DEPS = {"numpy", "numba", "llvmlite"}


def module_name(path: Path, root: Path) -> str:
    """Dotted module name of ``path`` under ``root`` (a package is its __init__)."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _string_targets(node: ast.Call) -> Iterator[str]:
    """Module names passed as strings to import_module, __import__, entry points."""
    func = node.func
    name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
    args = [*node.args, *(k.value for k in node.keywords)]
    for arg in args:
        if not (isinstance(arg, ast.Constant) and isinstance(arg.value, str)):
            continue
        text = arg.value
        if name in ("import_module", "__import__") or (
            ":" in text and text.split(":")[0].split(".")[0] in PACKAGES
        ):
            yield text.split(":")[0]


def imports(path: Path, known: set[str]) -> set[str]:
    """Every module ``path`` imports (first-party names resolved to modules)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out: set[str] = set()

    def resolve(name: str) -> str:
        while name and name.split(".")[0] in PACKAGES and name not in known:
            name = name.rpartition(".")[0]
        return name

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(resolve(a.name) or a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            for alias in node.names:
                full = f"{node.module}.{alias.name}"
                out.add(full if full in known else resolve(node.module) or node.module)
        elif isinstance(node, ast.Call):
            out.update(resolve(t) or t for t in _string_targets(node))
    return out


def floor(module: str) -> int:
    """Index in :data:`FLOORS` of the floor ``module`` lives on."""
    module = ALIASES.get(module, module)
    best = -1
    for i, prefix in enumerate(FLOORS):
        inside = module == prefix or module.startswith(prefix + ".")
        if inside and (best < 0 or len(prefix) > len(FLOORS[best])):
            best = i
    return best


def graph(root: Path) -> dict[str, set[str]]:
    """First-party import graph of the tree at ``root``."""
    paths = {
        module_name(p, root): p
        for pkg in PACKAGES
        if (root / pkg).is_dir()
        for p in sorted((root / pkg).rglob("*.py"))
    }
    known = set(paths)
    return {
        m: {t for t in imports(p, known) if t in known and t != m}
        for m, p in paths.items()
    }


def upward(edges: dict[str, set[str]]) -> dict[str, list[str]]:
    """Imports of a higher floor, by importing module."""
    bad: dict[str, list[str]] = {}
    for m, targets in edges.items():
        up = sorted(t for t in targets if floor(t) > floor(m))
        # a package's __init__ may gather its own subpackages' public names
        up = [t for t in up if not (m in PACKAGES and t.startswith(m + "."))]
        if up:
            bad[m] = up
    return bad


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []
    counter = [0]
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10 * len(edges) + 100))

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def impure(root: Path) -> dict[str, list[str]]:
    """Third-party imports beyond numpy/numba in the pure floors."""
    allowed = PURE_DEPS | set(PACKAGES) | set(sys.stdlib_module_names)
    known = set(graph(root))
    bad: dict[str, list[str]] = {}
    for pkg in PACKAGES:
        for p in sorted((root / pkg).rglob("*.py")) if (root / pkg).is_dir() else []:
            m = module_name(p, root)
            if floor(m) < 0 or FLOORS[floor(m)] not in PURE:
                continue
            extra = sorted({i.split(".")[0] for i in imports(p, known)} - allowed)
            if extra:
                bad[m] = extra
    return bad


def frameworks_in_pure(root: Path) -> dict[str, list[str]]:
    """Client frameworks imported by the pure floors (a subset of :func:`impure`)."""
    return {
        m: [x for x in extra if x in FRAMEWORKS]
        for m, extra in impure(root).items()
        if set(extra) & FRAMEWORKS
    }


# ------------------------------------------------------------------ the repository
def test_imports_go_downward_only() -> None:
    bad = upward(graph(ROOT))
    assert not bad, f"modules import a higher floor: {bad}"


def test_no_import_circle_between_files() -> None:
    found = circles(graph(ROOT))
    assert not found, f"import circles: {found}"


def test_pure_floors_use_numpy_and_numba_only() -> None:
    bad = impure(ROOT)
    assert not bad, f"pure floors import more than numpy/numba: {bad}"


def test_every_module_has_a_floor() -> None:
    lost = [m for m in graph(ROOT) if floor(m) < 0]
    assert not lost


def test_only_the_console_script_sits_on_top() -> None:
    edges = graph(ROOT)
    users = sorted(m for m, t in edges.items() if "train.cli" in t)
    assert users == [], f"train.cli is imported by {users}"


# ------------------------------------------------------------ the checker itself
def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir(exist_ok=True)
        (tmp_path / pkg / "__init__.py").touch()
    for sub in ("masenv/simulator", "masenv/clients", "train/bench"):
        (tmp_path / sub).mkdir(parents=True, exist_ok=True)
        (tmp_path / sub / "__init__.py").touch()
    return tmp_path


@pytest.mark.parametrize(
    ("files", "offender"),
    [
        # the v1 console script in masenv reaching up into train
        (
            {"masenv/cli.py": "import train.bench.x\n", "train/bench/x.py": ""},
            "masenv.cli",
        ),
        # a lazy import inside a function
        (
            {"masenv/simulator/k.py": "def f():\n    from agents.p import g\n"},
            "masenv.simulator.k",
        ),
        # an upward import through importlib
        (
            {
                "masenv/cli.py": "import importlib\n"
                "importlib.import_module('train.bench.x')\n",
                "train/bench/x.py": "",
            },
            "masenv.cli",
        ),
        # the simulator reaching into the client floor
        (
            {"masenv/simulator/k.py": "from masenv.clients import g\n"},
            "masenv.simulator.k",
        ),
        # a module under train importing the console script
        (
            {"train/bench/x.py": "from train.cli import main\n", "train/cli.py": ""},
            "train.bench.x",
        ),
    ],
)
def test_the_checker_sees_upward_imports(
    tmp_path: Path, files: dict[str, str], offender: str
) -> None:
    root = _tree(tmp_path, files)
    bad = upward(graph(root))
    if offender == "train.bench.x":
        assert "train.cli" in graph(root)[offender]
        assert floor("train.cli") > floor(offender)
    assert offender in bad


def test_the_checker_sees_circles(tmp_path: Path) -> None:
    root = _tree(
        tmp_path,
        {
            "masenv/simulator/config.py": "def f():\n"
            "    from masenv.simulator import graph\n",
            "masenv/simulator/graph.py": "from masenv.simulator.config import X\n",
            "agents/a.py": "from typing import TYPE_CHECKING\n"
            "if TYPE_CHECKING:\n    from agents.b import B\n",
            "agents/b.py": "import agents.a\n",
        },
    )
    found = circles(graph(root))
    assert ["masenv.simulator.config", "masenv.simulator.graph"] in found
    assert ["agents.a", "agents.b"] in found


def test_the_checker_sees_frameworks_in_kernels(tmp_path: Path) -> None:
    root = _tree(
        tmp_path,
        {
            "masenv/simulator/k.py": "import numpy\nimport torch\n",
            "controllers/c.py": "def f():\n    import gymnasium\n",
            "masenv/clients/ok.py": "import torch\n",
        },
    )
    bad = frameworks_in_pure(root)
    assert bad == {"masenv.simulator.k": ["torch"], "controllers.c": ["gymnasium"]}
