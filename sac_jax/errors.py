"""The error of a user's mistake, importable without JAX's or MuJoCo's start-up."""


class ConfigError(ValueError):
    """A user-facing configuration mistake; its message is one line."""


# Step counters, sizes and indices on the device are int32; so is every count they are compared with.
INT32_MAX = 2**31 - 1
