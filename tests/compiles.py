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



class Retraced:
    """No program read from the on-disk cache (``immorl_jax.disk_cache``, on for the session:
    conftest) inside the block, for a test that counts traces: a program an earlier test stored
    would be read, not traced, and the count would say nothing of how often the code traces it.
    Each program is traced, lowered and stored again (``program_cache.retracing``), and XLA's
    compile cache, which the session shares, serves its compiled code: the count sees every
    trace, and what the session compiled once is not compiled again."""

    def __enter__(self):
        from immorl_jax import program_cache

        self.scope = program_cache.retracing()
        self.scope.__enter__()
        return self

    def __exit__(self, *exc):
        self.scope.__exit__(*exc)
