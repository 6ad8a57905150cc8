"""The error of a user's mistake, importable without JAX's or MuJoCo's start-up."""


class ConfigError(ValueError):
    """A user-facing configuration mistake; its message is one line."""
