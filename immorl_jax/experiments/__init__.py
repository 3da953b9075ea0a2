"""The paper's protocols (section 5.1): configs and presets, the IM/RM training run, the test
phase, Experiment 1 (Table 4) and Experiment 2 (Tables 5-8)."""

from immorl_jax.experiments.config import CONDITIONS, IMMORLConfig, METHODS, PRESETS, preset
from immorl_jax.experiments.training import ProposalRecords, RunState, run, run_seeds
from immorl_jax.experiments.exp1 import PAPER_TABLE_4, experiment1, format_table
from immorl_jax.experiments.exp2 import PAPER_TABLES, experiment2, format_tables

__all__ = [
    "CONDITIONS", "IMMORLConfig", "METHODS", "PAPER_TABLES", "PAPER_TABLE_4", "PRESETS",
    "ProposalRecords", "RunState", "experiment1", "experiment2", "format_table", "format_tables",
    "preset", "run", "run_seeds",
]
