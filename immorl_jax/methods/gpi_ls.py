"""GPI-LS as a method of Experiment 2: multi-policy MO Q-learning whose next weight is the corner
where GPI over the set improves most (Alegre et al. 2023, "Sample-efficient multi-objective
learning via generalized policy improvement prioritization", section 4.1 and Algorithm 1, in
its tabular form: morl-baselines' ``MPMOQLearning(weight_selection_algo="gpi-ls")``).

Everything but the weight selection is MPMOQL-OLS's (``methods.mpmoql``): vector Q-learning at
each weight, OLS's rule for the set, GPI at a test preference. The selection
(``baselines.gpi.gpi_ls_select``): after the one-hot weights, the GPI policy is measured at up to
``gpi_ls_corners`` corners of the set's surface, and the corner where the best measured GPI
value exceeds the set's by most is trained next (a corner solved before may be chosen again).
Those rollouts are counted as evaluation experience (``result["episodes"]``).
"""

from __future__ import annotations

import dataclasses

from immorl_jax.baselines import gpi
from immorl_jax.learners import sql
from immorl_jax.methods import mpmoql
from immorl_jax.settings import setting


@dataclasses.dataclass(frozen=True)
class Settings(mpmoql.Settings):
    """GPI-LS's config fields: MPMOQL-OLS's and the corners its selection measures."""

    # a set of K policies on the 2- or 3-objective simplex has at most about 2K + 1 distinct
    # corners, so 24 measures every one of a 10-policy set's
    gpi_ls_corners: int = setting(24, "GPI-LS: the most corners of the set's surface whose GPI policy is measured "
                                      "per weight (each eval_episodes greedy rollouts)", positive=True)


@dataclasses.dataclass(frozen=True)
class Static(mpmoql.Static):
    """GPI-LS's shape-setting fields."""

    gpi_ls_corners: int  # the corners measured per weight (a fixed batch of rollouts)


class GPILS(mpmoql.MPMOQL):
    """Multi-policy MO Q-learning with GPI-LS's weight selection, acting by GPI (Alegre et al. 2023)."""

    name = "gpi-ls"
    label = "GPI-LS"
    doc = "GPI-LS (Alegre et al. 2023): multi-policy MO Q-learning at the corners where GPI improves most"
    order = 6
    colour = "tab:brown"
    Settings = Settings
    Static = Static

    def choose(self, env, run):
        """GPI-LS's selection (``baselines.gpi.gpi_ls_select``), its rollouts those of OLS's
        value measurements (``eval_episodes`` each)."""
        return gpi.gpi_ls_select(sql.make_rollouts(env, run.eval_episodes), run.own.gpi_ls_corners)
