"""MJX's two implementations of a project task's physics (`jax`, the one the project runs, and
`warp`, MuJoCo Warp behind MJX's FFI) against MuJoCo C in float64, from the same states.

    pip install -e ".[warp]"       # warp-lang: MJX carries its own copy of MuJoCo Warp
    python benchmarks/physics/warp_parity.py --tasks halfcheetah ant --steps 1 5 80
    python benchmarks/physics/warp_parity.py --tasks ant --steps 1 --time-envs 128 1024   # a GPU

Both implementations run batched (`jax.vmap` over `--envs` states) inside one `jit`, the physics
steps in a `fori_loop`, as the project's env step runs them. On a CPU, Warp's kernels run on the
host (for checking, not for speed). MJX's warp path has no `rne_postconstraint`, which fills the
contact forces (`cfrc_ext`) that Ant observes; MuJoCo (C and Warp alike) computes them within the
step's forward pass when a sensor needs them, so a task that observes contact forces gets an
accelerometer on its root body here, which changes no dynamics. Those are the forces of the step's
own forward pass, not of the call after the step that Gymnasium makes (and C's column here): the
two agree at rest only, so the cfrc_ext rows compare like with like only once the Ant has settled.
Prints, per task and step count, the largest absolute difference from MuJoCo C of each
implementation. `--time-envs N ...` then times one env step (the task's frame skip of physics
steps, and the contact forces where it observes them) of N envs for each implementation, after a
compiling call, as the mean of `--repeats` calls. Each figure is printed as soon as it is measured
and, with `--out DIR`, written to DIR/warp_parity-<card>.json.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def with_contact_force_probe(xml_path: str):
    """The task's model with an accelerometer on its root body (so the forward pass fills cfrc_ext)."""
    import mujoco

    spec = mujoco.MjSpec.from_file(xml_path)
    root = spec.worldbody.first_body()
    root.add_site(name="contact_force_probe")
    spec.add_sensor(
        name="contact_force_probe",
        type=mujoco.mjtSensor.mjSENS_ACCELEROMETER,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname="contact_force_probe",
    )
    return spec.compile()


def task_model(task: str):
    """(C model as the project's env configures it, observes contact forces, frame skip)."""
    import envs
    from envs.mjx_env import gymnasium_asset

    env = envs.make(task)
    while hasattr(env, "env"):
        env = env.env
    if not env.observes_contact_forces:
        return env.mj_model, False, env.frame_skip
    model = with_contact_force_probe(gymnasium_asset(env.xml_file))
    env.configure_model(model)
    model.opt.iterations = env.mj_model.opt.iterations  # the env's solver limits
    model.opt.ls_iterations = env.mj_model.opt.ls_iterations
    return model, True, env.frame_skip


def world_data(model, mx, impl: str, worlds: int):
    """MJX's data for one of `worlds` worlds. Warp keeps one contact pool for every world of a call,
    so it is sized as the project's env sizes it (`envs.warp_physics`); with MJX's default pool (48
    contacts) a batch of Ants overflows it and drops contacts, which changes the physics timed."""
    from mujoco import mjx

    if impl != "warp":
        return mjx.make_data(mx)
    from envs.warp_physics import CONSTRAINTS_PER_WORLD, CONTACTS_PER_WORLD

    return mjx.make_data(
        model, impl="warp", naconmax=CONTACTS_PER_WORLD * worlds, njmax=CONSTRAINTS_PER_WORLD
    )


def mjx_steps(model, impl: str, qpos, qvel, ctrl, steps: int, contact_forces: bool):
    """(qpos, qvel, cfrc_ext) after `steps` physics steps of each state, batched in one jit."""
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    mx = mjx.put_model(model, impl=impl)
    n = qpos.shape[0]

    def one(qp, qv, c):
        data = world_data(model, mx, impl, n)
        data = mjx.forward(mx, data.replace(qpos=qp, qvel=qv)).replace(ctrl=c)
        data = jax.lax.fori_loop(0, steps, lambda _, d: mjx.step(mx, d), data)
        if impl == "jax" and contact_forces:
            data = mjx.rne_postconstraint(mx, data)
        return data.qpos, data.qvel, data.cfrc_ext

    f32 = [jnp.asarray(x, jnp.float32) for x in (qpos, qvel, ctrl)]
    return [np.asarray(x, np.float64) for x in jax.jit(jax.vmap(one))(*f32)]


def env_step_ms(model, impl: str, n: int, frame_skip: int, contact_forces: bool, repeats: int) -> float:
    """Milliseconds per env step of `n` envs (from the initial state, random controls)."""
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    mx = mjx.put_model(model, impl=impl)

    def init(_):
        return mjx.forward(mx, world_data(model, mx, impl, n))

    def step(data, ctrl):
        data = jax.lax.fori_loop(0, frame_skip, lambda _, d: mjx.step(mx, d), data.replace(ctrl=ctrl))
        return mjx.rne_postconstraint(mx, data) if impl == "jax" and contact_forces else data

    data = jax.jit(jax.vmap(init))(jnp.arange(n))
    ctrl = jax.random.uniform(jax.random.key(0), (n, model.nu), minval=-1.0, maxval=1.0)
    stepped = jax.jit(jax.vmap(step))
    data = jax.block_until_ready(stepped(data, ctrl))  # compiles
    started = time.perf_counter()
    for _ in range(repeats):
        data = stepped(data, ctrl)
    jax.block_until_ready(data)
    return 1000.0 * (time.perf_counter() - started) / repeats


def c_steps(model, qpos, qvel, ctrl, steps: int):
    import mujoco

    out = []
    for qp, qv, c in zip(qpos, qvel, ctrl, strict=True):
        data = mujoco.MjData(model)
        data.qpos[:], data.qvel[:] = qp, qv
        mujoco.mj_forward(model, data)
        data.ctrl[:] = c
        for _ in range(steps):
            mujoco.mj_step(model, data)
        mujoco.mj_rnePostConstraint(model, data)
        out.append((data.qpos.copy(), data.qvel.copy(), data.cfrc_ext.copy()))
    return [np.stack(x) for x in zip(*out, strict=True)]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--tasks", nargs="+", default=["halfcheetah", "ant"])
    parser.add_argument("--steps", nargs="+", type=int, default=[1, 5, 80], help="physics steps per check")
    parser.add_argument("--envs", type=int, default=2, help="states checked at once (vmapped)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--time-envs", nargs="*", type=int, default=[], help="env counts to time")
    parser.add_argument("--repeats", type=int, default=20, help="timed env steps per count")
    parser.add_argument(
        "--out", default=None, help="folder for warp_parity-<card>.json, rewritten after each result"
    )
    args = parser.parse_args()
    try:
        import warp  # noqa: F401
    except ImportError:
        sys.exit("error: warp-lang is not installed; pip install warp-lang, then run this again")

    from benchmarks.common import commit, device_name, write_rows

    meta = dict(device=device_name(), commit=commit(), command=" ".join(["python", *sys.argv]))
    rows = []

    def record(row: dict, line: str) -> None:
        """Prints a result as soon as it is measured and rewrites the file, so that a run cut off
        later (a device call's limit) still leaves every figure it had."""
        rows.append(row)
        print(line, flush=True)
        if args.out:
            write_rows(args.out, "warp_parity", meta, rows)

    print(f"{'task':<12} {'steps':>5} {'field':<9} {'|jax - C|':>10} {'|warp - C|':>11} {'max |C|':>9}")
    models = {task: task_model(task) for task in args.tasks}  # (model, contact forces, frame skip)
    for task, (model, contact_forces, _) in models.items():
        rng = np.random.default_rng(args.seed)
        qpos = np.asarray(model.qpos0)[None] + rng.uniform(-0.1, 0.1, (args.envs, model.nq))
        qvel = rng.normal(0.0, 0.1, (args.envs, model.nv))
        ctrl = rng.uniform(-1.0, 1.0, (args.envs, model.nu))
        for steps in args.steps:
            ref = c_steps(model, qpos, qvel, ctrl, steps)
            got = {
                impl: mjx_steps(model, impl, qpos, qvel, ctrl, steps, contact_forces)
                for impl in ("jax", "warp")
            }
            names = ("qpos", "qvel", "cfrc_ext") if contact_forces else ("qpos", "qvel")
            for i, name in enumerate(names):
                jax_diff, warp_diff = (float(np.abs(got[impl][i] - ref[i]).max()) for impl in ("jax", "warp"))
                scale = float(np.abs(ref[i]).max())
                record(
                    dict(
                        kind="parity",
                        task=task,
                        steps=steps,
                        field=name,
                        jax_diff=jax_diff,
                        warp_diff=warp_diff,
                        max_abs_c=scale,
                    ),
                    f"{task:<12} {steps:>5} {name:<9} {jax_diff:>10.1e} {warp_diff:>11.1e} {scale:>9.1e}",
                )
    if args.time_envs:
        print(f"\nms per env step on {meta['device']}")
        print(f"{'task':<12} {'envs':>6} {'jax':>9} {'warp':>9} {'jax / warp':>11}")
    for task, (model, contact_forces, frame_skip) in models.items():
        for n in args.time_envs:
            ms = {
                i: env_step_ms(model, i, n, frame_skip, contact_forces, args.repeats) for i in ("jax", "warp")
            }
            record(
                dict(kind="env_step_ms", task=task, envs=n, jax_ms=ms["jax"], warp_ms=ms["warp"]),
                f"{task:<12} {n:>6} {ms['jax']:>9.2f} {ms['warp']:>9.2f} {ms['jax'] / ms['warp']:>10.2f}x",
            )


if __name__ == "__main__":
    main()
