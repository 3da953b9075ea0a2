"""Preference explorers (paper section 4.2; SPEC section 5).

``predictor`` is the reward predictor (Table 2) with its fixed-capacity dataset; ``ddpg`` the
DDPG learner (Table 3, Eq. 6-10) with Ornstein-Uhlenbeck noise and the simplex map; ``replay``
its pure replay buffer. The uniform proposals of the warm-up and of the random explorer
(RM-MORL) come from ``immorl_jax.preferences``, which the test protocol and TLO share. The loop
that ties them to S-QL and RFPB is ``immorl_jax.methods.immorl`` (compiled on its own by
``immorl_jax.experiments.training``).
"""

from immorl_jax.explorers import ddpg, predictor, replay

__all__ = ["ddpg", "predictor", "replay"]
