"""A test helper: which XLA programs JAX compiles inside a block."""

import logging

import jax


class Compiled:
    """The names of the XLA programs JAX compiles inside the block (``jax_log_compiles``)."""

    def __enter__(self):
        self.names = []
        names = self.names

        class Handler(logging.Handler):
            def emit(self, record):
                message = record.getMessage()
                if message.startswith("Compiling "):
                    names.append(message.split()[1])

        self.handler, self.logger = Handler(), logging.getLogger("jax")
        self.level = self.logger.level
        self.logger.addHandler(self.handler)
        self.logger.setLevel(logging.WARNING)
        self.scope = jax.log_compiles(True)
        self.scope.__enter__()
        return self

    def __exit__(self, *exc):
        self.scope.__exit__(*exc)
        self.logger.removeHandler(self.handler)
        self.logger.setLevel(self.level)
