"""Building the simulated drawing world from flattened ``vsa_cube_sim`` parameters.

Parameters as in ``config/vsa_cube_sim.yaml`` (mm / deg there, SI here). The arm chain, the
drawing plane and the modules' spring parameters come from the caller (arm and vsa configs), so
this module reads no configuration file; the only file it opens is a height map the parameters
name explicitly (``surface.type: file``), through :func:`.surface.load_height_map`.

API: :class:`WorldConfig`, :func:`world_config_from_parameters`, :func:`make_surface`,
:func:`build_sim`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence, Tuple, Union

from ..arm.dh import DHChain
from ..arm.gravity import LinkInertia
from ..config_files import require
from ..errors import ConfigError
from ..parameter_table import Param
from ..vsa.elastic import ElasticParams
from .surface import GridHeightMap, HeightMap, WavySurface, load_height_map
from .vsa_arm import ArmSimParams, PlaneFrame, VsaArmSim

NODE_NAME = 'vsa_cube_sim'
CONFIG_FILE = 'config/vsa_cube_sim.yaml'

_POS = dict(range=(0.0, 1e6), exclusive_min=True)      # a finite number > 0
#: The world keys of ``config/vsa_cube_sim.yaml`` (mm / deg there): the one source of their type,
#: range and unit. :func:`world_config_from_parameters` checks them against it; the node declares
#: them (the world file's values as defaults, read at start only); the shipped file is tested against
#: the defaults here. Why each default: doc/simulation.md ("Defaults and why").
WORLD_PARAMETERS = (
    Param('rate_hz', 200.0, 'simulation / publishing rate', 'Hz', **_POS),
    Param('pen.radius_mm', 6.0, 'felt tip radius (seed 000 sec. V)', 'mm', **_POS),
    Param('surface.type', 'wavy', "'wavy' or 'file' (a height map)"),
    Param('surface.file', '', 'type file: height map (.csv in mm with # x0/y0/dx/dy header lines, or .npz x, y, z '
          'in m), relative to the world file'),
    Param('surface.waviness_height_mm', 11.7, 'W_h, peak to trough (seed 000 sec. V)', 'mm', range=(0.0, 1e6)),
    Param('surface.waviness_spacing_mm', 28.6, 'W_s, spacing between peaks (seed 000 sec. V)', 'mm', **_POS),
    Param('surface.angle_deg', 0.0, 'pattern rotation about the plane normal', 'deg', range=(-360.0, 360.0)),
    Param('surface.phase_mm', [0.0, 0.0], 'a peak sits here (plane x, y from the circle centre)', 'mm'),
    Param('reference_height_mm', -7.5, "commanded pen tip (the circle's drawing plane) above the surface's mean "
          'plane', 'mm', range=(-1e6, 1e6)),
    Param('contact.friction_coefficient', 0.3, 'Coulomb friction felt / paper (assumed)', range=(0.0, 1e6)),
    Param('contact.stick_velocity_mm_s', 1.0, 'friction regularisation: below this sliding speed the tip sticks',
          'mm/s', **_POS),
    Param('contact.barrier_distance_mm', 0.1, 'non-penetration barrier acts within this clearance', 'mm', **_POS),
    Param('contact.barrier_stiffness_n_per_m', 2000.0, 'barrier scale', 'N/m', **_POS),
    Param('contact.contact_threshold_n', 0.01, 'in_contact when the normal force reaches this', 'N', **_POS),
    Param('gravity.enabled', True, 'simulate gravity'),
    Param('gravity.vector', [0.0, -9.81, 0.0], "gravity in the arm's base frame (up = +y0 = drawing-plane normal)",
          'm/s^2'),
    Param('module_servo.bandwidth_hz', 8.0, 'first-order motor position loop (assumed)', 'Hz', **_POS),
    Param('module_servo.speed_limit_rad_s', 6.0, 'motor speed limit (assumed)', 'rad/s', **_POS),
    Param('solver.torque_tolerance_nm', 1e-5, 'quasi-static equilibrium residual', 'Nm', **_POS),
    Param('solver.max_iterations', 80, 'solver iterations per step', range=(1, 1_000_000)),
    Param('dynamics.enabled', False, 'false: quasi-static rest per step (the paper); true: implicit Euler with the '
          'link inertias and joint damping'),
    Param('dynamics.joint_damping_nms_per_rad', 0.05, 'viscous damping on each shaft (assumed), dynamics only',
          'Nm s/rad', range=(0.0, 1e6)),
    Param('gravity_compensation', True, 'feed-forward gravity compensation of the equilibrium references (the '
          'trial runner and the module bridge; not the simulated physics)'),
)
_WORLD = {p.name: p for p in WORLD_PARAMETERS}
_KINDS = {'double': float, 'integer': int, 'bool': bool, 'string': str}


@dataclass(frozen=True)
class SurfaceSpec:
    """What surface to build: ``kind`` 'wavy' or 'file', wavy parameters (m, rad) or a file path."""

    kind: str = 'wavy'
    waviness_height: float = 0.0117
    waviness_spacing: float = 0.0286
    angle: float = 0.0
    phase: Tuple[float, float] = (0.0, 0.0)
    file: Optional[Path] = None


@dataclass(frozen=True)
class WorldConfig:
    """Simulator settings (SI): solver/physics params, surface, reference height (the link inertia
    is the arm's: ``arm.links.*`` of the arm config, :func:`~vsa_cubebot_control.design_setup.load_links`)."""

    sim: ArmSimParams
    surface: SurfaceSpec
    reference_height: float        # m, commanded pen tip above the surface's mean plane
    gravity_compensation: bool
    source: str = '<parameters>'

def _numbers(params: Mapping[str, Any], key: str, count: int, source: str) -> Tuple[float, ...]:
    if key not in params:
        raise ConfigError(source, f'missing key "{key}"')
    value = params[key]
    if (not isinstance(value, (list, tuple)) or len(value) != count
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)):
        raise ConfigError(source, f'"{key}" must be a list of {count} finite numbers, got {value!r}')
    return tuple(float(v) for v in value)


def _get(params: Mapping[str, Any], key: str, source: str) -> Any:
    """``params[key]``: present, of the table's type (an int is a float too), finite, in the table's range."""
    p = _WORLD[key]
    value = require(params, key, _KINDS[p.kind], source)
    if p.range is not None and not p.in_range(value):
        raise ConfigError(source, f'"{key}" = {value!r} outside {p.interval}' + (f' {p.unit}' if p.unit else ''))
    return value


def world_config_from_parameters(params: Mapping[str, Any], source: str = '<parameters>',
                                 base_dir: Union[str, Path, None] = None) -> WorldConfig:
    """Parse flattened ``vsa_cube_sim`` parameters (the world keys of :data:`WORLD_PARAMETERS`; other
    keys are ignored, except the link inertia that moved to the arm config); a bad entry raises
    :class:`ConfigError`."""
    moved = sorted(k for k in params if k.startswith('links.'))
    if moved:
        raise ConfigError(source, f'{", ".join(moved)}: the link inertia is the arm\'s now: arm.links.mass_kg / '
                                  'com_mm of the arm config (config/vsa_cubebot_arm.yaml)')
    rate = _get(params, 'rate_hz', source)
    radius = _get(params, 'pen.radius_mm', source) * 1e-3
    kind = params.get('surface.type', 'wavy')
    if kind not in ('wavy', 'file'):
        raise ConfigError(source, f'"surface.type" = {kind!r}, allowed: "wavy", "file"')
    file_path = None
    if kind == 'file':
        name = params.get('surface.file', '')
        if not isinstance(name, str) or not name:
            raise ConfigError(source, '"surface.file" must name a height map file when surface.type is "file"')
        file_path = Path(name)
        if not file_path.is_absolute() and base_dir is not None:
            file_path = Path(base_dir) / file_path
    spec = SurfaceSpec(
        kind=kind,
        waviness_height=_get(params, 'surface.waviness_height_mm', source) * 1e-3,
        waviness_spacing=_get(params, 'surface.waviness_spacing_mm', source) * 1e-3,
        angle=math.radians(_get(params, 'surface.angle_deg', source)),
        phase=tuple(v * 1e-3 for v in _numbers(params, 'surface.phase_mm', 2, source)),
        file=file_path)
    ref = _get(params, 'reference_height_mm', source) * 1e-3
    gravity_on = _get(params, 'gravity.enabled', source)
    gvec = _numbers(params, 'gravity.vector', 3, source) if gravity_on else (0.0, 0.0, 0.0)
    sim = ArmSimParams(
        rate_hz=rate, pen_radius=radius,
        friction=_get(params, 'contact.friction_coefficient', source),
        stick_velocity=_get(params, 'contact.stick_velocity_mm_s', source) * 1e-3,
        barrier_distance=_get(params, 'contact.barrier_distance_mm', source) * 1e-3,
        barrier_stiffness=_get(params, 'contact.barrier_stiffness_n_per_m', source),
        contact_threshold=_get(params, 'contact.contact_threshold_n', source),
        servo_bandwidth_hz=_get(params, 'module_servo.bandwidth_hz', source),
        servo_speed_limit=_get(params, 'module_servo.speed_limit_rad_s', source),
        gravity=gvec,
        torque_tolerance=_get(params, 'solver.torque_tolerance_nm', source),
        max_iterations=_get(params, 'solver.max_iterations', source),
        dynamics=_get(params, 'dynamics.enabled', source) if 'dynamics.enabled' in params
        else _WORLD['dynamics.enabled'].default,
        joint_damping=(_get(params, 'dynamics.joint_damping_nms_per_rad', source)
                       if 'dynamics.joint_damping_nms_per_rad' in params
                       else _WORLD['dynamics.joint_damping_nms_per_rad'].default))
    comp = _get(params, 'gravity_compensation', source)
    return WorldConfig(sim=sim, surface=spec, reference_height=ref, gravity_compensation=comp,
                       source=source)


def make_surface(spec: SurfaceSpec, reference_height: float) -> HeightMap:
    """The surface placed so that the drawing plane is ``reference_height`` (m) above its mean plane.

    For a file height map "mean plane" is the height map's own zero.
    """
    offset = -float(reference_height)
    if spec.kind == 'file':
        return load_height_map(spec.file, offset=offset)
    return WavySurface(spec.waviness_height, spec.waviness_spacing, offset, spec.angle, spec.phase)


def build_sim(world: WorldConfig, chain: DHChain, links: LinkInertia, modules: Sequence[ElasticParams],
              plane: PlaneFrame, reference_height: Optional[float] = None,
              surface: Optional[HeightMap] = None) -> VsaArmSim:
    """A :class:`VsaArmSim` for ``world`` and the arm (``chain``, ``links``), the surface at
    ``reference_height`` or the configured one."""
    if surface is None:
        ref = world.reference_height if reference_height is None else reference_height
        surface = make_surface(world.surface, ref)
    return VsaArmSim(chain, links, modules, surface, plane, world.sim)


__all__ = ['CONFIG_FILE', 'NODE_NAME', 'WORLD_PARAMETERS', 'SurfaceSpec', 'WorldConfig', 'world_config_from_parameters',
           'make_surface', 'build_sim', 'GridHeightMap']
