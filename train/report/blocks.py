"""The report's blocks: which command makes each README table, and where it lives.

A block is one table (and its figures) in the README or a ``docs/`` page. Its text
sits between two markers, ``<!-- report:NAME -->`` and ``<!-- /report:NAME -->``,
and is the file :attr:`ReportBlock.show` of the output directory
``docs/report/NAME/`` that the block's command wrote. ``masenv report`` runs the
commands and rewrites the marked text; ``masenv report --check`` only compares the
marked text with the stored outputs, so a number in the README that no command
printed is found by the test suite.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = ["BLOCKS", "RESULTS_DIR", "ReportBlock", "block_names"]

#: Where the blocks' command outputs are stored, relative to the repository root.
RESULTS_DIR = Path("docs") / "report"


@dataclass(frozen=True)
class ReportBlock:
    """One generated table.

    Parameters
    ----------
    name : str
        Marker name and folder under :data:`RESULTS_DIR`.
    argv : tuple of str
        The ``masenv`` command that makes it, without ``--out``.
    show : str
        File of the output directory that the marked text holds.
    """

    name: str
    argv: tuple[str, ...]
    show: str = "results.md"

    def __post_init__(self) -> None:
        if not self.name or not all(c.isalnum() or c in "-_" for c in self.name):
            raise ValueError(
                f"ReportBlock.name: letters, digits, - and _ only: {self.name!r}"
            )
        if not self.argv or self.argv[0] not in ("bench", "speed", "simulate"):
            raise ValueError(
                f"ReportBlock.argv: a bench/speed/simulate command: {self.argv}"
            )
        if "--out" in self.argv:
            raise ValueError("ReportBlock.argv: --out is set by the report")

    def out_dir(self, root: Path) -> Path:
        """The block's output directory under ``root``."""
        return root / RESULTS_DIR / self.name

    def command(self) -> str:
        """The command line as a user types it."""
        return " ".join(("masenv", *self.argv, "--out", str(RESULTS_DIR / self.name)))


_DEFAULT_ROWS = (
    "atcbaic,atcbaic-tuned,atcbaic-nocomp,atcbaic-adaptive-inverse,lk,dsc,pid,pid-ff,"
    "ppo,ppo-residual,ars"
)

#: Rows of the held-out suite: every scripted and learned row of the default table
#: that runs on other scenarios (the learned ones with their ``default`` bundles).
_HELDOUT_ROWS = (
    "atcbaic,atcbaic-tuned,atcbaic-nocomp,lk,dsc,pid,pid-ff,ppo,ppo-residual,ars"
)

#: Every generated table, in the order ``masenv report`` makes them.
BLOCKS: tuple[ReportBlock, ...] = (
    ReportBlock(
        "bench-default", ("bench", "--controllers", _DEFAULT_ROWS, "--decompose")
    ),
    ReportBlock(
        "bench-heldout", ("bench", "--suite", "heldout", "--controllers", _HELDOUT_ROWS)
    ),
    # transfer of the default bundles, unchanged, to 20 agents of the same types
    ReportBlock(
        "bench-large-20",
        (
            "bench",
            "--scenario",
            "large-20",
            "--controllers",
            "atcbaic,pid,ppo,ars",
            "--policy",
            "models/default/ppo",
            "--policy",
            "models/default/ars",
        ),
    ),
    # the backlash study (docs/backlash.md): every shipped row of the scenario
    # docs/performance.md: every default speed case side by side in one process
    ReportBlock("speed", ("speed",)),
    # docs/performance.md: the batched PPO trainer, env in the loop vs zero-cost env
    ReportBlock(
        "speed-ppo",
        (
            "speed",
            "--cases",
            "ppo_batched,ppo_zero_cost_batched",
            "--repeats",
            "3",
            "--memory-steps",
            "0",
        ),
    ),
    ReportBlock(
        "bench-backlash-unknown",
        ("bench", "--scenario", "backlash-unknown", "--decompose"),
    ),
    ReportBlock(
        "bench-backlash-wide-drift",
        ("bench", "--scenario", "backlash-wide-drift", "--decompose"),
    ),
    ReportBlock(
        "bench-backlash-asym",
        ("bench", "--scenario", "backlash-asym", "--decompose"),
    ),
    ReportBlock(
        "bench-backlash-mismatch",
        (
            "bench",
            "--scenario",
            "backlash-mismatch",
            "--controllers",
            "atcbaic,atcbaic-nocomp,atcbaic-adaptive-inverse,lk,dsc,pid,ppo,ppo-residual",
            "--decompose",
        ),
    ),
)


def block_names() -> tuple[str, ...]:
    """Names of :data:`BLOCKS`."""
    return tuple(b.name for b in BLOCKS)
