"""The VSA-CubeBot URDF from the package's config files (one source per fact).

Kinematics: the DH chain of ``config/vsa_cubebot_arm.yaml`` (what the planner, the optimiser and the
simulator use); link masses / centres of mass, felt-tip radius and motor speed limit:
``config/vsa_cube_sim.yaml``; joint position limits: ``config/vsa_cube.yaml``; drawing geometry
(cube size, pen, ASSUMED values): the ``vsa_cubebot`` block of ``config/arm_models.yaml``.
``tools/gen_urdf.py`` writes the result to ``config/urdf/vsa_cubebot.urdf``; a test checks that
the committed file equals it.

API: :func:`vsa_cubebot_urdf_text`, :data:`VSA_CUBEBOT_URDF` (the installed file's relative path).
"""

from pathlib import Path
from typing import Optional

from .config_files import load_parameters, read_yaml, share_file
from .design_setup import load_chain, load_links
from .servo.urdf_gen import vsa_cubebot_urdf
from .sim.world import CONFIG_FILE, NODE_NAME, world_config_from_parameters
from .vsa.module_config import load_vsa_config

VSA_CUBEBOT_URDF = 'config/urdf/vsa_cubebot.urdf'


def vsa_cubebot_urdf_text(root: Optional[Path] = None) -> str:
    """URDF text built from the config files under ``root`` (default: the installed share dir)."""
    def path(rel: str) -> Path:
        return Path(root) / rel if root is not None else share_file(rel)

    chain = load_chain(path('config/vsa_cubebot_arm.yaml'))
    links = load_links(path('config/vsa_cubebot_arm.yaml'))
    world_file = path(CONFIG_FILE)
    world = world_config_from_parameters(load_parameters(world_file, NODE_NAME), str(world_file),
                                         base_dir=world_file.parent)
    modules = load_vsa_config(path('config/vsa_cube.yaml')).joint_modules()
    geometry = read_yaml(path('config/arm_models.yaml'))['vsa_cubebot']
    return vsa_cubebot_urdf(chain, links, geometry, world.sim.pen_radius,
                            [m.position_limit for m in modules][:chain.n], world.sim.servo_speed_limit)
