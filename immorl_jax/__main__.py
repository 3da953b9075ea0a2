"""``python -m immorl_jax``: the same as the ``immorl-jax`` console script (``immorl-jax --help``)."""

import sys

from immorl_jax.cli import main

if __name__ == "__main__":
    sys.exit(main())
