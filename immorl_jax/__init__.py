"""immorl_jax: a JAX reimplementation of IM-MORL (Abdelfattah, Kasmarik & Hu 2018).

``immorl_jax.make(name)`` builds a grid world; ``immorl_jax.learners`` holds scalarized
Q-learning (paper Algorithm 1), ``immorl_jax.rfpb`` the region bank (Algorithm 2),
``immorl_jax.explorers`` the predictor and DDPG (section 4.2), ``immorl_jax.experiments`` the
IM-MORL / RM-MORL run, the test protocol, Experiment 1 (``immorl_jax.experiments.experiment1``)
and Experiment 2 (``immorl_jax.experiments.experiment2``), ``immorl_jax.baselines`` OLS and
TLO, ``immorl_jax.preferences`` the uniform preference draws they share, ``immorl_jax.metrics``
the paper's metrics, ``immorl_jax.evaluate`` the score of any outside agent on their scale
(``score_policy``). Subpackages load on first use.

Devices: importing ``immorl_jax`` changes no JAX or XLA setting. On a CPU, call
``immorl_jax.use_host_devices()`` first, before any JAX computation (a notebook's first cell),
to get one XLA CPU device per core (or ``use_host_devices(n)``, or ``$IMMORL_JAX_HOST_DEVICES``),
over which batched runs shard (``immorl_jax.host``); the command line, the benchmarks and the
notebooks make this call. Called after JAX has started, it changes nothing and warns.
"""

import importlib

from immorl_jax.envs import make
from immorl_jax.host import use_host_devices

__version__ = "0.1.0"
_SUBMODULES = ("baselines", "envs", "evaluate", "experiments", "explorers", "host", "interop", "learners", "methods",
               "metrics", "oracle", "parallel", "preferences", "report", "rfpb", "settings", "validation")
__all__ = ["make", "use_host_devices", "__version__", *_SUBMODULES]


def __getattr__(name):
    # ``immorl_jax.experiments.experiment1(...)`` works after a plain ``import immorl_jax``,
    # without making every import pay for flax and optax.
    if name in _SUBMODULES:
        return importlib.import_module(f"immorl_jax.{name}")
    raise AttributeError(f"module 'immorl_jax' has no attribute {name!r}")
