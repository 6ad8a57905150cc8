"""How faithful: the project's MJX tasks against Gymnasium's MuJoCo originals, and what their
contacts and solver options cost."""
