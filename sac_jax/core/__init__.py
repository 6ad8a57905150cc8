"""The core: the pure SAC update and everything it needs (networks, distributions, losses, the
optimisers, the observation normaliser, the replay ring and its sampling). Nothing here imports
the loop, the driver or the environments."""
