"""Saving and loading agent parameters with orbax."""

from __future__ import annotations

import os

import orbax.checkpoint as ocp

from sac_jax.agent import SACState


def save_final(path: str, state: SACState) -> None:
    """Writes the agent's state (every parameter, target, optimiser state, alpha, normaliser)."""
    with ocp.StandardCheckpointer() as checkpointer:
        checkpointer.save(os.path.abspath(path), state._asdict())


def load_final(path: str, like: SACState) -> SACState:
    """Reads a state written by `save_final`; `like` supplies the tree structure and shapes."""
    with ocp.StandardCheckpointer() as checkpointer:
        restored = checkpointer.restore(os.path.abspath(path), like._asdict())
    return SACState(**restored)
