"""benchmarks/physics/warp_parity.py: the contact-force probe that lets MJX's warp path return Ant's
contact forces, and the script's refusal without warp-lang."""

import importlib.util
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_the_contact_force_probe_changes_no_dynamics_and_fills_the_contact_forces():
    import mujoco

    import envs
    from benchmarks.physics.warp_parity import task_model
    from envs.mjx_env import gymnasium_asset

    probed, contact_forces, frame_skip = task_model("ant")
    assert contact_forces and frame_skip == 5
    env = envs.make("ant")
    while hasattr(env, "env"):
        env = env.env
    plain = mujoco.MjModel.from_xml_path(gymnasium_asset(env.xml_file))
    env.configure_model(plain)
    plain.opt.iterations, plain.opt.ls_iterations = probed.opt.iterations, probed.opt.ls_iterations
    assert probed.nsensor == plain.nsensor + 1
    rng = np.random.default_rng(0)
    datas = [mujoco.MjData(m) for m in (probed, plain)]
    for data in datas:
        data.qpos[:] = plain.qpos0 + np.random.default_rng(1).uniform(-0.1, 0.1, plain.nq)
    for _ in range(100):  # the Ant falls onto its legs: contacts from about step 30
        ctrl = rng.uniform(-1.0, 1.0, plain.nu)
        for data, model in zip(datas, (probed, plain), strict=True):
            data.ctrl[:] = ctrl
            mujoco.mj_step(model, data)
    np.testing.assert_array_equal(datas[0].qpos, datas[1].qpos)
    np.testing.assert_array_equal(datas[0].qvel, datas[1].qvel)
    # The probed model's step fills the contact forces itself (inside the step, where its sensors
    # are computed); the plain one leaves them at zero until mj_rnePostConstraint is called.
    assert np.abs(datas[0].cfrc_ext).max() > 0.1 and np.abs(datas[1].cfrc_ext).max() == 0.0


@pytest.mark.skipif(importlib.util.find_spec("warp") is not None, reason="warp-lang is installed here")
def test_without_warp_the_script_says_what_to_install_in_one_line():
    result = subprocess.run(
        [sys.executable, "benchmarks/physics/warp_parity.py"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    lines = result.stderr.strip().splitlines()
    assert result.returncode != 0 and lines == [
        "error: warp-lang is not installed; pip install warp-lang, then run this again"
    ]
