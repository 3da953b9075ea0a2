"""immorl_jax: a JAX reimplementation of IM-MORL (Abdelfattah, Kasmarik & Hu 2018).

``immorl_jax.make(name)`` builds a grid world; ``immorl_jax.learners`` holds scalarized
Q-learning (paper Algorithm 1), batched over seeds with ``vmap``.
"""

from immorl_jax import _platform

_platform.configure_host_devices()

from immorl_jax.envs import make  # noqa: E402  (after the host-device set-up, on purpose)

__version__ = "0.1.0"
__all__ = ["make", "__version__"]
