"""The paper's protocols (section 5.1): configs and presets, the IM/RM training run, the test
phase, Experiment 1 (Table 4) and Experiment 2 (Tables 5-8); configurations as jobs
(``jobs.Job``, ``jobs.run``), sweeps (``sweep``), the paper's grid (``reproduce.paper_jobs``) and
the named ablations (``ablations``).

The experiment functions load on first use, so that ``python -m immorl_jax.experiments.exp2``
does not import its own module twice.
"""

import importlib

from immorl_jax.experiments.config import CONDITIONS, IMMORLConfig, PRESETS, preset

_LAZY = {
    "experiment1": "exp1", "format_table": "exp1", "PAPER_TABLE_4": "exp1",
    "experiment2": "exp2", "format_tables": "exp2", "PAPER_TABLES": "exp2",
    "ProposalRecords": "training", "RunState": "training", "run": "training", "run_seeds": "training",
    "Job": "jobs", "sweep": "jobs", "paper_jobs": "reproduce", "ablation_jobs": "ablations",
}

__all__ = [
    "CONDITIONS", "IMMORLConfig", "METHODS", "PRESETS", "preset", *_LAZY,
]


def __getattr__(name):
    if name == "METHODS":  # the registry's names, so an outside package's method counts too
        from immorl_jax import methods

        return methods.names()
    if name in _LAZY:
        return getattr(importlib.import_module(f"immorl_jax.experiments.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'immorl_jax.experiments' has no attribute {name!r}")
