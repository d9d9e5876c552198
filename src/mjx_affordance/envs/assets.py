"""Loading the robots' MJCF files shipped with the package."""

import functools
import importlib.resources

import mujoco


@functools.cache
def load_mj_model(xml_name: str) -> mujoco.MjModel:
    """Loads a packaged MJCF (``arm.xml``, ``hexapod.xml``) as a C MuJoCo model (cached).

    Raises:
      FileNotFoundError: the name is not one of the packaged assets.
      ValueError: MuJoCo cannot compile the file.
    """
    path = importlib.resources.files("mjx_affordance") / "envs" / "assets" / xml_name
    if not path.is_file():
        known = sorted(p.name for p in path.parent.iterdir() if p.name.endswith(".xml"))
        raise FileNotFoundError(f"no packaged MJCF named {xml_name!r}; known: {known}")
    return load_mj_model_from_path(str(path))


def load_mj_model_from_path(path: str) -> mujoco.MjModel:
    """Compiles an MJCF file, turning MuJoCo's errors into a ValueError that names the file."""
    try:
        return mujoco.MjModel.from_xml_path(path)
    except ValueError as err:  # mujoco raises ValueError with the parser's message
        raise ValueError(f"cannot compile MJCF {path}: {err}") from err
