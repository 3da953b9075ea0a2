"""``python -m immorl_jax.cli``: the same as the ``immorl-jax`` console script."""

import sys

from immorl_jax.cli import main

sys.exit(main())
