"""The errors of a user's mistake, in a module that imports nothing, so that the command-line
tools, checkpointing, rendering and plotting need not import validation, the agent or the
environments (MuJoCo) to raise or catch them."""


class ConfigError(ValueError):
    """A user-facing configuration mistake; its message is one line."""


class CheckpointError(ConfigError):
    """A checkpoint that is missing, unreadable or does not fit the run; the message is one line."""


class UnreadableCheckpoint(CheckpointError):
    """A checkpoint whose files do not read back (damaged or cut short)."""

    def __init__(self, path: str, reason: str):
        super().__init__(f"checkpoint {path} is unreadable ({reason})")
        self.path, self.reason = path, reason


# Step counters, sizes and indices on the device are int32; so is every count they are compared with.
INT32_MAX = 2**31 - 1
