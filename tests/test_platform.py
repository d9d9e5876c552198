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


def test_cpu_flag_is_skipped_with_a_gpu_plugin(monkeypatch):
    # jaxlib's CUDA builds abort on the CPU-only flag, so configure() leaves it out there.
    assert not platform._accelerator_plugin_installed()  # this machine has no GPU plugin

    class FakeDist:
        metadata = {"Name": "jax-cuda13-plugin"}

    monkeypatch.setattr(platform.importlib.metadata, "distributions", lambda: [FakeDist()])
    assert platform._accelerator_plugin_installed()
    monkeypatch.setenv("JAX_PLATFORMS", "cpu")
    assert not platform._accelerator_plugin_installed()
    monkeypatch.delenv("JAX_PLATFORMS")
    monkeypatch.setenv("XLA_FLAGS", "")
    platform.configure()
    assert platform.CPU_XLA_FLAG not in platform.os.environ["XLA_FLAGS"]


def test_versions_names_the_installed_packages_and_leaves_out_the_rest():
    found = platform.versions(("jax", "mujoco-mjx", "no-such-package"))
    assert found == {
        "jax": jax.__version__,
        "mujoco-mjx": platform.importlib.metadata.version("mujoco-mjx"),
    }
    assert set(platform.versions()) <= set(platform.RECORDED_PACKAGES)
