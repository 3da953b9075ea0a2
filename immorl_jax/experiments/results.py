"""Results files: written so that an interrupted run never leaves a broken one."""

from __future__ import annotations

import json
import os


def write_json(path: str, payload) -> None:
    """Writes ``payload`` as JSON to ``path`` atomically (a temporary file, then a rename)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(payload, f, indent=1)
    os.replace(tmp, path)
