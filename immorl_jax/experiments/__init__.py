"""The paper's protocols (section 5.1): configs and presets, the IM/RM training run, Experiment 1."""

from immorl_jax.experiments.config import IMMORLConfig, METHODS, PRESETS, preset
from immorl_jax.experiments.training import ProposalRecords, RunState, run, run_seeds
from immorl_jax.experiments.exp1 import PAPER_TABLE_4, experiment1, format_table

__all__ = [
    "IMMORLConfig", "METHODS", "PAPER_TABLE_4", "PRESETS", "ProposalRecords", "RunState",
    "experiment1", "format_table", "preset", "run", "run_seeds",
]
