"""Marked blocks in Markdown files: find them, render them, replace them.

A block is written as::

    <!-- report:NAME -->
    ...text...
    <!-- /report:NAME -->

and the text between the markers is owned by ``masenv report``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Marked", "find_blocks", "render", "replace_blocks"]

_BLOCK = re.compile(
    r"^<!-- report:(?P<name>[\w-]+) -->\n(?P<body>.*?)^<!-- /report:(?P=name) -->$",
    re.M | re.S,
)
_OPEN = re.compile(r"^<!-- (/?)report:([\w-]+) -->$", re.M)


@dataclass(frozen=True)
class Marked:
    """One marked block of a file."""

    path: Path
    name: str
    body: str


def find_blocks(path: Path) -> list[Marked]:
    """The marked blocks of ``path``.

    Raises
    ------
    ValueError
        If a marker is unpaired (an opening without its closing one, or nested).
    """
    text = path.read_text()
    found = [Marked(path, m["name"], m["body"]) for m in _BLOCK.finditer(text)]
    if 2 * len(found) != len(_OPEN.findall(text)):
        raise ValueError(f"{path}: unpaired report markers")
    return found


def render(command: str, shown: str) -> str:
    """Block text: the stored output, then the line that names its command."""
    return f"{shown.rstrip()}\n\n<sub>Made by `{command}` (`masenv report`).</sub>\n"


def replace_blocks(path: Path, bodies: dict[str, str]) -> bool:
    """Replace the text of every block of ``path`` named in ``bodies``.

    Returns
    -------
    bool
        Whether the file changed.
    """
    text = path.read_text()

    def sub(m: re.Match[str]) -> str:
        name = m["name"]
        body = bodies.get(name, m["body"])
        return f"<!-- report:{name} -->\n{body}<!-- /report:{name} -->"

    new = _BLOCK.sub(sub, text)
    if new != text:
        path.write_text(new)
    return new != text
