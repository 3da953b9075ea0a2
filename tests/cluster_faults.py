"""A task that fails on purpose, importable by worker processes (they get the test's sys.path)."""

import glob
import os
import time


def fail_once_saved(task, runs_dir: str, n_saved: int, timeout: float = 300.0):
    """Raises once ``n_saved`` results files are in ``runs_dir``: the other tasks have come back
    and been saved, whatever the machine's speed (a LocalCluster's workers share the disk)."""
    deadline = time.monotonic() + timeout
    while len(glob.glob(os.path.join(runs_dir, "*.json"))) < n_saved and time.monotonic() < deadline:
        time.sleep(0.1)
    raise RuntimeError("a task failed on purpose")
