"""Loading the VSA-CubeBot arm, circle task and stiffness-design settings from ``config/``.

``config/vsa_cubebot_arm.yaml`` (ROS 2 parameter YAML, node key ``/**``) holds ``arm.*``,
``circle.*`` and ``stiffness_design.*``; the joint stiffness bounds default to the usable range
of each joint's module in ``config/vsa_cube.yaml`` (read by :mod:`.vsa.module_config`, the range
the preset lookup clamps to) unless the arm file sets ``arm.stiffness_min/max`` (one value per
joint) or carries its own ``vsa_cube.usable_stiffness_*`` keys. Every malformed entry raises :class:`ConfigError` naming file and key.

API: :func:`load_chain`, :func:`load_design_config` -> :class:`DesignConfig`.
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Union

import numpy as np

from .arm.circle import CircleTask
from .arm.dh import DHChain
from .arm.gravity import LinkInertia
from .config_files import load_parameters, require, share_file
from .errors import ConfigError, InputError
from .sim.world import CONFIG_FILE as SIM_CONFIG_FILE, NODE_NAME as SIM_NODE_NAME, world_config_from_parameters
from .stiffness.drawing_error import DrawingLoads
from .stiffness.joint import StiffnessBounds
from .vsa.module_config import load_vsa_config

ARM_CONFIG = 'config/vsa_cubebot_arm.yaml'
LINKS_PREFIX = 'arm.links.'
NODE_NAME = 'trajectory_planner'

PathLike = Union[str, Path]


@dataclass(frozen=True, eq=False)
class DesignConfig:
    """Everything the offline circle design needs, in SI units."""

    chain: DHChain
    task: CircleTask
    bounds: StiffnessBounds    # (n,) joint stiffness lower / upper bounds, Nm/rad, built once here
    sigma_ratio: float         # sigma_max / sigma_min
    sigma_min: float           # N/m; 0 = fit to the feasible optimum (see stiffness.conservative)
    contact_force: float       # N, 0 = plain congruence transformation
    friction: float            # Coulomb coefficient paper/pen (conservative option only)
    source: str
    #: The module configuration (``config/vsa_cube.yaml``) the bounds were read from (None = the
    #: installed one); :func:`~.circle_design.design_circle` looks the presets up in the same file.
    vsa_cube_path: Optional[str] = None
    #: Link masses and centres of mass (``arm.links.*``), the arm's own facts: the simulator, the
    #: module bridge's gravity compensation and the drawing-error objective read them from here.
    links: Optional[LinkInertia] = None

    @property
    def lower(self) -> np.ndarray:
        """(n,) joint stiffness lower bounds, Nm/rad."""
        return self.bounds.lower

    @property
    def upper(self) -> np.ndarray:
        """(n,) joint stiffness upper bounds, Nm/rad."""
        return self.bounds.upper


def _params(path: Optional[PathLike]) -> tuple:
    p = Path(path) if path is not None else share_file(ARM_CONFIG)
    return load_parameters(p, NODE_NAME), str(p)


def load_chain(path: Optional[PathLike] = None) -> DHChain:
    """The DH chain of ``path`` (default: the installed ``config/vsa_cubebot_arm.yaml``)."""
    params, source = _params(path)
    return _chain(params, source)


def load_links(path: Optional[PathLike] = None) -> LinkInertia:
    """The link inertia (``arm.links.mass_kg`` / ``com_mm``) of ``path`` (default: the installed
    ``config/vsa_cubebot_arm.yaml``), one link per joint of its chain."""
    params, source = _params(path)
    return _links(params, source, _chain(params, source).n)


def _links(params: Mapping[str, Any], source: str, n: int) -> LinkInertia:
    links = LinkInertia.from_parameters(params, source, prefix=LINKS_PREFIX)
    if links.n != n:
        raise ConfigError(source, f'"{LINKS_PREFIX}mass_kg" has {links.n} masses, the arm has {n} joints')
    return links


def _chain(params: Mapping[str, Any], source: str) -> DHChain:
    try:
        return DHChain.from_parameters(params, source)
    except InputError as exc:
        raise ConfigError(source, str(exc)) from None


def _bounds(params: Dict[str, Any], source: str, n: int,
            vsa_cube_path: Optional[PathLike]) -> StiffnessBounds:
    """Per-joint stiffness bounds: the arm file's own (``arm.stiffness_min/max``, or its own
    ``vsa_cube.usable_stiffness_*`` keys), else each joint module's usable range from the module
    configuration (:meth:`~.vsa.module_config.VsaCubeConfig.joint_stiffness_range`)."""
    default = None
    out = []
    for k, (side, key) in enumerate((('min', 'usable_stiffness_min'), ('max', 'usable_stiffness_max'))):
        own = f'arm.stiffness_{side}'
        if own in params:
            value = params[own]
            if not (isinstance(value, (list, tuple)) and len(value) == n and all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
                raise ConfigError(source, f'"{own}" must be a list of {n} numbers (Nm/rad, one per joint), '
                                          f'got {value!r}')
            arr = np.array(value, dtype=float)
            if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
                raise ConfigError(source, f'"{own}" = {value!r}: each must be finite and > 0 Nm/rad')
            out.append(arr)
        elif f'vsa_cube.{key}' in params:  # the arm file states a range of its own
            out.append(np.full(n, require(params, f'vsa_cube.{key}', float, source, minimum=np.finfo(float).tiny)))
        else:
            if default is None:
                modules = load_vsa_config(vsa_cube_path, node_name=NODE_NAME)
                default = modules.joint_stiffness_range()
                if default[0].size != n:
                    raise ConfigError(modules.source, f'joint_module_ids names {default[0].size} modules; the arm '
                                                      f'({source}) has {n} joints')
            out.append(default[k])
    lower, upper = out
    bad = np.flatnonzero(lower > upper)
    if bad.size:
        i = int(bad[0])
        raise ConfigError(source, f'joint {i + 1} stiffness bounds: lower {float(lower[i])!r} > upper {float(upper[i])!r} Nm/rad '
                                  f'(need 0 < lower <= upper)')
    return StiffnessBounds(lower, upper)


def load_design_config(path: Optional[PathLike] = None,
                       vsa_cube_path: Optional[PathLike] = None) -> DesignConfig:
    """Arm, circle and stiffness-design settings (default: the installed config files)."""
    params, source = _params(path)
    chain = _chain(params, source)
    task = CircleTask.from_parameters(params, source)
    bounds = _bounds(params, source, chain.n, vsa_cube_path)
    ratio = require(params, 'stiffness_design.sigma_ratio', float, source, minimum=1.0)
    if ratio <= 1.0:
        raise ConfigError(source, f'"stiffness_design.sigma_ratio" = {ratio!r} must be > 1 '
                                  f'(stiffer in the plane than along its normal)')
    sigma_min = require(params, 'stiffness_design.sigma_min_n_per_m', float, source, minimum=0.0)
    force = require(params, 'stiffness_design.contact_force_n', float, source, minimum=0.0)
    mu = require(params, 'stiffness_design.friction_coefficient', float, source, minimum=0.0) \
        if 'stiffness_design.friction_coefficient' in params else 0.0
    return DesignConfig(chain=chain, task=task, bounds=bounds, sigma_ratio=ratio,
                        sigma_min=sigma_min, contact_force=force, friction=mu, source=source,
                        vsa_cube_path=str(vsa_cube_path) if vsa_cube_path is not None else None,
                        links=_links(params, source, chain.n))


@dataclass(frozen=True)
class DrawingModel:
    """What the drawing-error objective needs beyond the arm (SI): link inertia and gravity
    (for the gravity torque and stiffness), the modules' spring parameter a (1/rad, per joint),
    the pen-tip radius (m) and the planner's load statistics (:class:`DrawingLoads`)."""

    links: Any
    gravity: tuple
    spring_a: np.ndarray
    pen_radius: float
    loads: Any
    gravity_compensation: bool


def load_drawing_model(world_config: Optional[PathLike] = None, vsa_cube_path: Optional[PathLike] = None,
                       mass_error_std: float = 0.0, arm_config: Optional[PathLike] = None) -> DrawingModel:
    """The drawing-error model from ``config/vsa_cube_sim.yaml`` (surface statistics W_h, W_s,
    reference height, friction, gravity, pen radius; default: the installed file),
    ``config/vsa_cubebot_arm.yaml`` (link masses) and ``config/vsa_cube.yaml`` (spring a per joint module). The surface's placement (phase, angle)
    is not used: the planner does not know it. Without gravity compensation the model's gravity
    terms still describe the loaded springs, but the sag itself is not modelled (a ConfigError
    says so)."""
    path = Path(world_config) if world_config else share_file(SIM_CONFIG_FILE)
    world = world_config_from_parameters(load_parameters(path, SIM_NODE_NAME), str(path), path.parent)
    if not world.gravity_compensation and any(world.sim.gravity):
        raise ConfigError(str(path), 'the drawing-error objective assumes gravity compensation (gravity_compensation: '
                                     'true): without it the arm sags by centimetres, outside its linear model')
    if world.surface.kind != 'wavy':
        raise ConfigError(str(path), 'the drawing-error objective takes its load statistics from a wavy surface '
                                     '(surface.type: wavy); give the statistics through DrawingLoads for a file map')
    try:
        loads = DrawingLoads.wavy(world.surface.waviness_height, world.surface.waviness_spacing,
                                  world.reference_height, friction=world.sim.friction,
                                  mass_error_std=mass_error_std)
    except InputError as exc:
        raise ConfigError(str(path), str(exc)) from None
    specs = load_vsa_config(vsa_cube_path).joint_modules()
    a = np.array([0.5 * (m.params.a1 + m.params.a2) for m in specs])
    return DrawingModel(links=load_links(arm_config), gravity=tuple(world.sim.gravity), spring_a=a,
                        pen_radius=float(world.sim.pen_radius), loads=loads,
                        gravity_compensation=world.gravity_compensation)
