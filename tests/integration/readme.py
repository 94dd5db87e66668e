"""The README's command blocks, as a new user would type them (shared by the walkthrough tests)."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

README = Path(__file__).resolve().parents[2] / "README.md"


def readme_commands(marker: str) -> list[list[str]]:
    """The ``eyesky`` commands of the bash block after ``<!-- marker -->``, each as its argv
    without the leading ``.venv/bin/eyesky`` (comments dropped, ``\\`` continuations joined)."""
    text = README.read_text(encoding="utf-8")
    block = re.search(rf"<!-- {re.escape(marker)} -->\s*```bash\n(.*?)```", text, re.S)
    assert block, f"README has no {marker} block"
    cmds = []
    for line in block.group(1).replace("\\\n", " ").splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            argv = shlex.split(line)
            assert argv[0] == ".venv/bin/eyesky", line
            cmds.append(argv[1:])
    return cmds
