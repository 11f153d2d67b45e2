"""How a study command names itself in its usage and messages.

From a checkout the commands run as ``python -m experiments.<name>``; installed, as the
console scripts ``pyproject.toml`` declares (``amppi-sweep``, ...). Each command's usage
line and its "rerun the same command" hints name the one that was typed.
"""

from __future__ import annotations

import sys
from pathlib import Path

__all__ = ["program"]


def program(name: str) -> str:
    """``amppi-<name>`` (underscores as dashes) when run as that console script, else
    ``python -m experiments.<name>``."""
    script = "amppi-" + name.replace("_", "-")
    return script if Path(sys.argv[0]).name == script else f"python -m experiments.{name}"
