"""``--cluster``: run a study's tasks on a Dask cluster (the ``cluster`` extra) instead of here.

- ``--cluster local:N`` starts a ``LocalCluster`` of N worker processes on this machine (one
  thread each) for the length of the command;
- ``--cluster tcp://HOST:PORT`` connects to a running scheduler (``dask scheduler`` on one
  host, ``dask worker tcp://HOST:PORT`` on each of the others; or ``dask-jobqueue`` on SLURM /
  PBS, see docs/scale.md).

The command hands ``jobs.run`` the client's ``concurrent.futures`` executor: every compiled
program's rows go to the workers as tasks, the results come back here and are written here,
so the workers need no shared folder. A worker lost mid-task has its task rerun on another
(the scheduler's ``allowed-failures``); a task that raises stops the study with its error,
the finished results kept.
"""

from __future__ import annotations

import contextlib
import os
import re

_LOCAL = re.compile(r"^local:(\d+)$")
_REMOTE = re.compile(r"^(tcp|tls|inproc|ucx|ws|wss)://\S+$")


def check(spec: str) -> str:
    """``spec`` if it is ``local:N`` (N >= 1) or a scheduler address, else a ``ValueError``."""
    m = _LOCAL.match(spec)
    if (m and int(m.group(1)) >= 1) or _REMOTE.match(spec):
        return spec
    raise ValueError(f"--cluster must be local:N (N >= 1 worker processes here) or a scheduler address "
                     f"such as tcp://HOST:8786, got {spec!r}")


def _distributed():
    try:
        import distributed
    except ImportError:
        raise ValueError("--cluster needs Dask's distributed: pip install \"immorl_jax[cluster]\"") from None
    return distributed


@contextlib.contextmanager
def executor(spec):
    """The executor ``--cluster spec`` asks for (None: none), open for the ``with`` block."""
    if not spec:
        yield None
        return
    distributed = _distributed()
    cluster = None
    m = _LOCAL.match(check(spec))
    if m:
        n = int(m.group(1))
        # Each worker one thread and its share of the cores as XLA CPU devices: N workers on C
        # cores do not oversubscribe them (the variable reaches the workers' use_host_devices).
        from immorl_jax import host

        flags = re.sub(r"--xla_force_host_platform_device_count=\S*", "", os.environ.get("XLA_FLAGS", "")).split()
        per_worker = max(1, host.default_host_devices() // n)
        env = {"XLA_FLAGS": " ".join(flags + [f"--xla_force_host_platform_device_count={per_worker}"])}
        cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                           dashboard_address=None, env=env)  # this machine only: loopback
        client = distributed.Client(cluster)
    else:
        client = distributed.Client(spec, timeout="30s")
    try:
        yield client.get_executor(pure=False)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
