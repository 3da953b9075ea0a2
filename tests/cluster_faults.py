"""A task that fails on purpose, importable by worker processes (they get the test's sys.path)."""

import time


def fail_later(task, delay: float = 4.0):
    time.sleep(delay)  # after the other tasks had time to finish
    raise RuntimeError("a task failed on purpose")
