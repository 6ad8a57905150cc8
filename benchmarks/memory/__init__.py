"""How much memory: growth over a long run, and what checkpoints hold on to."""
