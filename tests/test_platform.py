"""The CPU XLA setting is in effect and keeps MJX kinematics of the 9-body arm fast."""

import os
import time

import jax

from mjx_affordance import platform


def test_cpu_flag_is_applied():
    assert platform.CPU_XLA_FLAG in os.environ.get("XLA_FLAGS", "")


def test_nine_body_chain_kinematics_takes_milliseconds(reacher_model):
    from mujoco import mjx

    data = mjx.make_data(reacher_model)
    kinematics = jax.jit(mjx.kinematics).lower(reacher_model, data).compile()
    jax.block_until_ready(kinematics(reacher_model, data))
    start = time.perf_counter()
    for _ in range(10):
        out = kinematics(reacher_model, data)
    jax.block_until_ready(out)
    per_call = (time.perf_counter() - start) / 10
    # With XLA's CPU fusion emitters on, this is ~3.6 s per call (design.md); without, ~2 ms.
    assert per_call < 0.1, f"kinematics took {per_call:.3f} s per call"
