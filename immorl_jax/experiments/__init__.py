"""The paper's protocols (section 5.1): configs and presets, the IM/RM training run, Experiment 1."""

from immorl_jax.experiments.config import IMMORLConfig, METHODS, PRESETS, preset
from immorl_jax.experiments.training import ProposalRecords, RunState, run, run_seeds

__all__ = ["IMMORLConfig", "METHODS", "PRESETS", "ProposalRecords", "RunState", "preset", "run", "run_seeds"]
