"""The code blocks of a documentation page, for the tests that run them as written
(docs/api.md, docs/quickstart.md): one language's fenced blocks, in order."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def code_blocks(page: str, language: str) -> list[str]:
    """The ```LANGUAGE blocks of docs/PAGE, in the order they stand."""
    text = (ROOT / "docs" / page).read_text()
    return re.findall(rf"```{language}\n(.*?)```", text, re.DOTALL)


def exec_blocks(page: str, blocks: list[str], namespace: dict[str, object]) -> None:
    """Run Python blocks one after another in one namespace, as a reader would in one session."""
    for i, block in enumerate(blocks):
        exec(compile(block, f"docs/{page} (python block {i + 1})", "exec"), namespace)
