"""Every command starts without loading what only one command needs."""

from __future__ import annotations

import subprocess
import sys


def test_building_the_cli_loads_no_torch():
    """``eyesky --help`` (and every command before its own work) builds the whole parser:
    train-detector's defaults imported torch with it, 2-6 s of start-up for every command."""
    code = (
        "import sys\n"
        "from eyesky.cli.main import build_parser\n"
        "build_parser()\n"
        "print(sorted(m for m in sys.modules if m == 'torch' or m.startswith('torch.'))[:3])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
