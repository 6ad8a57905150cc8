"""The tools around a trained run: load a policy, play and render it, evaluate it in Gymnasium's
own MuJoCo, export it to NumPy, plot curves. Each runs as `python -m sac_jax.tools.<name>`."""
