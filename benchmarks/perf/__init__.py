"""How fast: the training loop, the pure update and the environments, against Brax's SAC."""
