"""The reacher: an 8-DoF arm among static obstacles, seen by an overhead depth camera (MJX).

Everything here is a pure function of an ``mjx.Model`` and arrays, written for ONE world; batch with
``jax.vmap`` over scenes and grid points. :class:`ReacherEnv` wraps the functions in brax's ``Env``
interface.

Shapes: scene obstacle positions [10, 3] (5 sphere slots then 5 cube slots), depth image
[24, 24], action [8] (absolute target angles in [-1, 1] rad), outcome [24] (ends of the 8 moving
segments, xyz each; the last three numbers are the tip).
"""

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs import base as brax_base
from flax import struct
from mujoco import mjx

from mjx_affordance import physics
from mjx_affordance.robots.reacher import constants as C

# Body ids in arm.xml: 0 world, 1 base, 2..9 segment1..segment8; the ends of segment1..7 are the
# origins of segment2..8, the end of segment8 is the `tip` site (checked in
# tests/robots/reacher/test_env.py).
_SEGMENT_END_BODIES = np.arange(3, 10)
_TIP_SITE = 0


@struct.dataclass
class Scene:
    """Obstacle placement of one scene.

    Attributes:
      mocap_pos: [10, 3] positions of the 5 sphere then 5 cube slots; unused slots are parked.
      active: [10] bool, which slots are in the scene.
    """

    mocap_pos: jax.Array
    active: jax.Array


def load_mj_model() -> mujoco.MjModel:
    """The arm as a C MuJoCo model (cached)."""
    return physics.load_mj_model(C.XML_NAME)


@functools.cache
def make_model() -> mjx.Model:
    """The arm as an MJX model (cached; forward simulation with the MJCF's solver settings)."""
    return mjx.put_model(load_mj_model())


def _parked_positions() -> np.ndarray:
    """[10, 3] far-apart parking spots under the floor."""
    x = np.concatenate([20.0 + 10.0 * np.arange(5), -20.0 - 10.0 * np.arange(5)])
    return np.stack([x, np.full(10, 40.0), np.full(10, C.PARK_Z)], axis=-1)


def empty_scene() -> Scene:
    """A scene with no obstacles."""
    return Scene(
        mocap_pos=jnp.asarray(_parked_positions(), jnp.float32),
        active=jnp.zeros(C.NUM_MOCAP, bool),
    )


def _sample_position(key: jax.Array) -> jax.Array:
    """One obstacle centre, U(low, high) resampled while inside the exclusion radius. [3]."""
    low, high = jnp.asarray(C.OBSTACLE_LOW), jnp.asarray(C.OBSTACLE_HIGH)

    def draw(carry):
        key, _ = carry
        key, sub = jax.random.split(key)
        return key, jax.random.uniform(sub, (3,), minval=low, maxval=high)

    def inside(carry):
        return jnp.sum(carry[1][:2] ** 2) < C.OBSTACLE_EXCLUSION_RADIUS**2

    _, pos = jax.lax.while_loop(inside, draw, draw((key, jnp.zeros(3))))
    return pos


def scene_from_objects(positions: jax.Array, is_sphere: jax.Array, present: jax.Array) -> Scene:
    """A scene from up to 5 objects.

    Args:
      positions: [5, 3] object centres.
      is_sphere: [5] bool, sphere (radius 4) or cube (half-size 2).
      present: [5] bool, which of the 5 objects exist.

    Raises:
      ValueError: the shapes do not match the model's 5 object slots (checked before tracing).
    """
    n = C.MAX_OBSTACLES
    for name, value, shape in (("positions", positions, (n, 3)), ("is_sphere", is_sphere, (n,)),
                               ("present", present, (n,))):  # fmt: skip
        if jnp.shape(value) != shape:
            raise ValueError(
                f"{name} must have shape {shape} (the model has {n} object slots), got "
                f"{jnp.shape(value)}"
            )
    parked = jnp.asarray(_parked_positions(), jnp.float32)
    active = jnp.concatenate([present & is_sphere, present & ~is_sphere])
    placed = jnp.concatenate([positions, positions]).astype(jnp.float32)
    return Scene(mocap_pos=jnp.where(active[:, None], placed, parked), active=active)


def sample_scene(
    key: jax.Array, max_obstacles: int = C.MAX_OBSTACLES, min_obstacles: int = 0
) -> Scene:
    """A random scene as the original's ``getSimsStates``: min..max obstacles (uniform count).

    Objects may overlap each other (as in the original); here they are static and never drift.
    """
    if not 0 <= min_obstacles <= max_obstacles <= C.MAX_OBSTACLES:
        raise ValueError(
            f"need 0 <= min_obstacles <= max_obstacles <= {C.MAX_OBSTACLES}, got "
            f"min_obstacles={min_obstacles}, max_obstacles={max_obstacles}"
        )
    count_key, type_key, pos_key = jax.random.split(key, 3)
    count = jax.random.randint(count_key, (), min_obstacles, max_obstacles + 1)
    is_sphere = jax.random.bernoulli(type_key, 0.5, (C.MAX_OBSTACLES,))
    positions = jax.vmap(_sample_position)(jax.random.split(pos_key, C.MAX_OBSTACLES))
    return scene_from_objects(positions, is_sphere, jnp.arange(C.MAX_OBSTACLES) < count)


def rest_data(model: mjx.Model, scene: Scene) -> mjx.Data:
    """The arm straight up and at rest in ``scene``, with positions (kinematics) computed.

    Only kinematics: enough for the camera and the outcome, and ``mjx.step`` recomputes the rest.
    """
    data = mjx.make_data(model)
    data = data.replace(mocap_pos=scene.mocap_pos.astype(data.mocap_pos.dtype))
    return mjx.kinematics(model, data)


@functools.cache
def _camera_rays() -> tuple[np.ndarray, np.ndarray]:
    """Unit ray directions [24*24, 3] (row-major, row 0 = +y) and their cosine to the axis."""
    centres = (np.arange(C.IMAGE_SIZE) + 0.5) / C.IMAGE_SIZE * 2.0 - 1.0
    half = np.tan(C.CAMERA_FOVY / 2.0)
    x, y = np.meshgrid(centres * half, -centres * half)  # columns grow with +x, rows with -y
    dirs = np.stack([x, y, -np.ones_like(x)], axis=-1).reshape(-1, 3)
    norm = np.linalg.norm(dirs, axis=-1, keepdims=True)
    return (dirs / norm).astype(np.float32), (1.0 / norm[:, 0]).astype(np.float32)


def depth_image(model: mjx.Model, data: mjx.Data) -> jax.Array:
    """The overhead camera's normalised linear depth, [24, 24] in [0, 1].

    Each pixel is ``(far - z) / (far - near)`` with ``z`` the eye-space depth, so the floor (at the
    far plane, 25 below the camera) is 0 and a surface at height h is ``h / 24.5``. The original fed
    ``1 - d`` of an OpenGL z-buffer (values in [0, 0.036]); this is the linear equivalent, scaled
    to use the unit interval. Wrapped in ``stop_gradient``: ray gradients are NaN for capsules.
    """
    dirs, cosine = _camera_rays()
    origin = jnp.array([0.0, 0.0, C.CAMERA_HEIGHT])
    dist, _ = jax.vmap(lambda v: mjx.ray(model, data, origin, v, C.RAY_GEOMGROUP))(dirs)
    z_eye = jnp.where(dist >= 0.0, dist * cosine, C.DEPTH_FAR)
    depth = jnp.clip((C.DEPTH_FAR - z_eye) / (C.DEPTH_FAR - C.DEPTH_NEAR), 0.0, 1.0)
    return jax.lax.stop_gradient(depth.reshape(C.IMAGE_SIZE, C.IMAGE_SIZE))


def simulate_action(
    model: mjx.Model, data: mjx.Data, action: jax.Array, n_substeps: int = C.N_SUBSTEPS
) -> mjx.Data:
    """Holds the target angles ``action`` [8] (clipped to [-1, 1]) for ``n_substeps`` steps."""
    if action.shape != (C.NUM_JOINTS,):
        raise ValueError(f"reacher action must have shape ({C.NUM_JOINTS},), got {action.shape}")
    target = jnp.clip(action, -1.0, 1.0).astype(data.qpos.dtype)
    data, _ = physics.hold_ctrl(model, data, target, n_substeps)
    return data


def segment_ends(data: mjx.Data) -> jax.Array:
    """Ends of the 8 moving segments, [8, 3]; row 7 is the tip."""
    return jnp.concatenate([data.xpos[_SEGMENT_END_BODIES], data.site_xpos[_TIP_SITE][None]])


def outcome(data: mjx.Data) -> jax.Array:
    """The predictor's target: segment ends flattened, [24]."""
    return segment_ends(data).reshape(-1)


def tip(data: mjx.Data) -> jax.Array:
    """The target space: the tip position, [3]."""
    return data.site_xpos[_TIP_SITE]


def scene_image(model: mjx.Model, scene: Scene) -> jax.Array:
    """The depth image [24, 24] of ``scene`` with the arm at rest (as the original took it)."""
    return depth_image(model, rest_data(model, scene))


def act_from_rest(model: mjx.Model, scene: Scene, action: jax.Array) -> jax.Array:
    """The outcome [24] of ``action`` [8] from rest in ``scene``."""
    return outcome(simulate_action(model, rest_data(model, scene), action))


class ReacherEnv(brax_base.Env):
    """brax ``Env`` over the pure functions above: one step is one reach (one action).

    ``reset`` samples a scene and returns the arm at rest with the depth image as observation
    (flattened, [576]); ``step`` holds the target angles for one action and reports the outcome
    ([24]) and the tip in ``info``. Reward is 0: tasks (issue-specific wrappers) define their own.
    """

    def __init__(
        self,
        model: mjx.Model | None = None,
        max_obstacles: int = C.MAX_OBSTACLES,
    ):
        self.model = make_model() if model is None else model
        self.max_obstacles = max_obstacles

    def reset(self, rng: jax.Array) -> brax_base.State:
        scene = sample_scene(rng, self.max_obstacles)
        data = rest_data(self.model, scene)
        obs = depth_image(self.model, data).reshape(-1)
        zero = jnp.zeros(())
        info = {"outcome": outcome(data), "tip": tip(data)}
        return brax_base.State(data, obs, zero, zero, {}, info)

    def step(self, state: brax_base.State, action: jax.Array) -> brax_base.State:
        data = simulate_action(self.model, state.pipeline_state, action)
        info = {**state.info, "outcome": outcome(data), "tip": tip(data)}
        return state.replace(pipeline_state=data, info=info)

    @property
    def observation_size(self) -> int:
        return C.IMAGE_SIZE * C.IMAGE_SIZE

    @property
    def action_size(self) -> int:
        return C.NUM_JOINTS

    @property
    def backend(self) -> str:
        return "mjx"
