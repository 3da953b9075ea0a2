"""Results on disk: one JSON file (and a CSV of its per-seed metrics) per configuration, named
by a hash of everything that determines the numbers, written so that no interruption leaves a
truncated or half-written file.

Layout of a results folder::

    DIR/runs/<env>-<method>-<condition>-<hash>.json   config, versions, seeds, per-seed
                                                      metrics, per-proposal records, the test
                                                      phase's per-preference medians and mean
                                                      vector returns
    DIR/runs/<env>-<method>-<condition>-<hash>.csv    one row per seed: its metrics

The hash covers the env, the seed count, the master key and every config field (not the
package versions, so an upgrade of a dependency does not throw finished runs away; they are
recorded in the file). A sweep skips a configuration whose JSON exists: an interrupted
``immorl-jax reproduce`` resumes where it stopped.
"""

from __future__ import annotations

import contextlib
import csv
import glob
import hashlib
import io
import json
import os
import platform
import sys
from typing import Dict, List, Optional

SCHEMA = 5  # bumped when a result's content changes meaning, so old files are not reused (5: random layouts keep a trade-off; adapted values, coverage sets)


def config_hash(env: str, seeds: int, key: int, config) -> str:
    """A 12-hex-digit hash of what determines a configuration's numbers: the env, seeds, key
    and the config fields its method reads (``IMMORLConfig.used_fields``), so configs that
    differ only in another method's fields are one run, one file."""
    spec = {"schema": SCHEMA, "env": env, "seeds": int(seeds), "key": int(key), "config": _hashed(config.as_dict())}
    text = json.dumps(spec, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


# Fields that change no number while off (the episode budget, a constant epsilon): left out of
# the hash then, so the runs of an episode budget keep the names they had before these fields.
_OFF_WHEN_UNSET = {"step_budget": ("step_budget",),
                   "epsilon_decay_steps": ("epsilon_decay_steps", "initial_epsilon")}


def _hashed(fields: dict) -> dict:
    out = dict(fields)
    for switch, names in _OFF_WHEN_UNSET.items():
        if out.get(switch) is None:
            for name in names:
                out.pop(name, None)
    return out


def versions() -> Dict[str, str]:
    """The versions a result was computed with (recorded, not hashed)."""
    import jax
    import jaxlib
    import numpy

    from immorl_jax import __version__

    return {"immorl_jax": __version__, "jax": jax.__version__, "jaxlib": jaxlib.__version__,
            "numpy": numpy.__version__, "python": platform.python_version(),
            "platform": f"{sys.platform} {platform.machine()}"}


def stem(env: str, method: str, condition: str, digest: str) -> str:
    return f"{env}-{method}-{condition}-{digest}"


def runs_dir(out_dir: str) -> str:
    return os.path.join(out_dir, "runs")


def atomic_write(path: str, text: str) -> None:
    """``text`` to ``path`` through a temporary file in the same folder and a rename: a reader
    (or a resumed sweep) sees the old file or the whole new one, never a part.

    The temporary is ``path.<pid>.tmp``; no reader here ever opens one (``find`` and
    ``load_all`` match final names only). An error or Ctrl-C mid-write removes it; a writer
    killed outright leaves it, and the next write of ``path`` removes it
    (``_remove_stale_temps``).
    """
    _remove_stale_temps(path)
    tmp = f"{path}.{os.getpid()}.tmp"
    try:
        with open(tmp, "w", newline="") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise


def _remove_stale_temps(path: str) -> None:
    """Removes the ``path.<pid>.tmp`` files whose writer process no longer runs.

    A SIGKILL (or power cut) between a write's open and its rename leaves the temporary: one
    file the size of a result per crash, never read, so only disk is lost, but it would pile
    up over many crashes. A resumed sweep rewrites exactly the configuration it was killed on,
    so cleaning at the next write of the same path removes its leftovers without scanning the
    folder. Only dead writers' files go: a live one (a second sweep on the same folder) may be
    mid-write. The test sees this host's processes only: a writer on another host sharing the
    folder (docs/scale.md gives each host its own) could lose its temporary, and its rename then
    fails loudly, leaving nothing half-written. A pid reused since the crash keeps the file.
    """
    if os.name != "posix":  # os.kill(pid, 0) tests a pid on POSIX only (on Windows it signals)
        return
    for tmp in glob.glob(glob.escape(path) + ".*.tmp"):
        pid = tmp[len(path) + 1:-len(".tmp")]
        if not pid.isdigit() or int(pid) == os.getpid():
            continue  # not a temporary of ours; or our own, which the open below truncates
        try:
            os.kill(int(pid), 0)
            continue  # alive (or a zombie not yet reaped): may be mid-write
        except ProcessLookupError:
            pass
        except OSError:  # PermissionError: alive, another user's
            continue
        with contextlib.suppress(OSError):  # gone already (another cleaner raced us)
            os.remove(tmp)


def write_json(path: str, payload, *, compact: bool = False) -> None:
    """Writes ``payload`` as JSON to ``path`` atomically (``compact``: no indentation, for
    files of long arrays)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    text = json.dumps(payload, separators=(",", ":")) if compact else json.dumps(payload, indent=1)
    atomic_write(path, text)


def _csv_text(result: dict) -> str:
    per_seed = result["metrics"]
    names = list(per_seed)
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(["env", "method", "condition", "seed", *names])
    for i in range(result["seeds"]):
        writer.writerow([result["env"], result["method"], result["condition"], i,
                         *(per_seed[n][i] for n in names)])
    return buf.getvalue()


def save(out_dir: str, result: dict) -> str:
    """Writes ``result`` (from ``jobs.run``) as its CSV, then its JSON; returns the JSON path.

    The JSON goes last: its presence is what marks the configuration finished.
    """
    folder = runs_dir(out_dir)
    os.makedirs(folder, exist_ok=True)
    base = os.path.join(folder, stem(result["env"], result["method"], result["condition"], result["hash"]))
    atomic_write(base + ".csv", _csv_text(result))
    write_json(base + ".json", result, compact=True)
    return base + ".json"


def find(out_dir: str, digest: str) -> Optional[str]:
    """The finished result file with this hash in ``out_dir``, or None."""
    hits = glob.glob(os.path.join(glob.escape(runs_dir(out_dir)), f"*-{digest}.json"))
    return hits[0] if hits else None


def load(path: str) -> dict:
    with open(path) as f:
        return json.load(f)


def load_all(out_dir: str) -> List[dict]:
    """Every finished result in ``out_dir`` (sorted by file name)."""
    paths = sorted(glob.glob(os.path.join(glob.escape(runs_dir(out_dir)), "*.json")))
    return [load(p) for p in paths]


# --- the manifest: what each study (the paper, an ablation) asked for -------------------------

MANIFEST = "manifest.json"


def read_manifest(out_dir: str) -> dict:
    """``DIR/manifest.json``: ``{"studies": {study: {"options": ..., "jobs": [...]}}}``."""
    path = os.path.join(out_dir, MANIFEST)
    if not os.path.exists(path):
        return {"studies": {}}
    return load(path)


def record_study(out_dir: str, study: str, jobs, options: dict) -> None:
    """Adds (or replaces) ``study``'s job list in the manifest, before its jobs run, so a report
    of an interrupted run knows what is still missing."""
    manifest = read_manifest(out_dir)
    manifest["studies"][study] = {
        "options": options,
        "jobs": [{"hash": j.hash, "env": j.env, "method": j.config.method,
                  "condition": j.config.condition, "label": j.label} for j in jobs],
    }
    write_json(os.path.join(out_dir, MANIFEST), manifest)
