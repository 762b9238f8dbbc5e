"""The offline design of seed 000: circle -> IK -> Sigma_d -> K_d -> optimal feasible joint stiffness.

:func:`design_circle` runs the whole pipeline and returns a :class:`CircleDesign`;
:meth:`CircleDesign.plan` builds the plan record printed by ``vsa-cubebot plan --json`` (the one
place where the per-point output is assembled: add per-point fields in
:meth:`CircleDesign.point_record`). Module presets are computed in :func:`design_circle` from the
VSA-Cube datasheet lookup (:mod:`vsa_cubebot_control.vsa`) and stored in the design. :func:`conservative_effect`
gives the figures quoted in ``doc/stiffness_design.md``.
"""

from dataclasses import dataclass, field, replace
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from ..arm.circle import circle_ik
from ..errors import ConfigError, InputError, SingularityError
from ..stiffness.conservative import conservative_congruence, fit_sigma_scale
from ..stiffness.joint import (StiffnessBounds, bound_pattern, congruence, solve_exact, stiffness_angle,
                               stiffness_cost)
from ..stiffness.workspace import optimal_sigma
from ..vsa.datasheet import PresetLookup
from ..vsa.module_config import VsaCubeConfig, load_vsa_config
from ..design_setup import DesignConfig, load_design_config, load_drawing_model
from ..stiffness.trajectory import drawing_error_joint_stiffness

#: Smallest singular value (m/rad) of the position Jacobian below which a point counts as singular.
JACOBIAN_TOL = 1e-6


@dataclass(frozen=True, eq=False)
class CircleDesign:
    """Result of :func:`design_circle` (SI units; N points, n joints)."""

    joint_names: tuple
    t: np.ndarray              # (N,) s, within one period
    q: np.ndarray              # (N, n) rad, equilibrium joint angles
    positions: np.ndarray      # (N, 3) m, desired pen-tip positions (base frame)
    tool_z: np.ndarray         # (3,) unit, base frame: tool z4 = plane normal; pen points along -z4
    residuals: np.ndarray      # (N,) m, |fk(q) - p|
    sigma: np.ndarray          # (3, 3) N/m, Sigma_d in the base frame (scale sigma_min)
    sigma_min: float           # N/m, the scale used
    contact_force: float       # N, 0 = plain congruence transformation
    friction: float            # Coulomb coefficient used with the contact force
    K_d: np.ndarray            # (N, n, n) Nm/rad, desired joint stiffness
    stiffness: np.ndarray      # (N, n) Nm/rad, optimal feasible diagonal
    cost: np.ndarray           # (N,) F(x) of eq. (20)
    angle: np.ndarray          # (N,) rad, angle between vec(K_d) and vec(K(x))
    pattern: np.ndarray        # (N, n) 'min' / 'max' / 'free'
    bounds: StiffnessBounds
    preset: np.ndarray         # (N, n) rad, module preset giving `stiffness` (datasheet lookup)
    preset_clamped: np.ndarray  # (N, n) bool, stiffness outside the module's usable range (clamped)
    extra: Dict[str, Any] = field(default_factory=dict)

    def point_record(self, k: int) -> Dict[str, Any]:
        """The plan entry of point k: ``{t, q, stiffness, preset, cost}`` (s, rad, Nm/rad, rad, F)."""
        return {'t': float(self.t[k]), 'q': [float(v) for v in self.q[k]],
                'stiffness': [float(v) for v in self.stiffness[k]],
                'preset': [float(v) for v in self.preset[k]], 'cost': float(self.cost[k])}

    def plan(self) -> Dict[str, Any]:
        """The plan record (JSON-ready): joint_names, bounds, points, and the design settings."""
        return {
            'joint_names': list(self.joint_names),
            'bounds': {'lower': self.bounds.lower.tolist(), 'upper': self.bounds.upper.tolist()},
            'points': [self.point_record(k) for k in range(len(self.t))],
            'units': {'t': 's', 'q': 'rad', 'stiffness': 'Nm/rad', 'preset': 'rad', 'bounds': 'Nm/rad',
                      'cost': ('m^2 (expected squared in-plane pen deflection)'
                               if self.extra.get('objective') == 'drawing_error'
                               else 'rad/Nm (F of seed 000 eq. (20))')},
            'design': {'objective': self.extra.get('objective', 'sec_beta'), 'sigma_min_n_per_m': self.sigma_min, 'sigma_ratio': float(self.sigma_ratio),
                       'contact_force_n': self.contact_force, 'friction': self.friction,
                       'tool_z_axis': self.tool_z.tolist(),
                       'max_position_residual_m': float(self.residuals.max()),
                       'presets_clamped': int(np.count_nonzero(self.preset_clamped))},
        }

    @property
    def sigma_ratio(self) -> float:
        w = np.linalg.eigvalsh(self.sigma)
        return float(w[-1] / w[0])


def design_circle(config: Optional[DesignConfig] = None, points: Optional[int] = None,
                  contact_force: Optional[float] = None, friction: Optional[float] = None,
                  modules: Optional[VsaCubeConfig] = None) -> CircleDesign:
    """Run the seed 000 design for ``config`` (default: the installed config files).

    ``modules``: the VSA-Cube module configuration whose datasheet lookup turns each joint
    stiffness into a preset (default: ``config.vsa_cube_path``, the file the default bounds were
    read from, else the installed ``config/vsa_cube.yaml``; joint i uses the module
    ``joint_module_ids[i]``). Joint stiffness bounds outside that module's usable range raise
    :class:`ConfigError` before anything is computed (see :func:`check_bounds_deliverable`).

    ``points`` overrides the number of circle samples; ``contact_force`` (N, >= 0) the pressing
    force of the conservative option (0 = plain CT, the paper's choice) and ``friction`` (>= 0)
    the Coulomb coefficient of the paper on the pen. With F > 0 the surface acts on the pen with
    F n - mu F v (n the plane normal, v the unit drawing direction) and
    K_d = J^T Sigma_d J + K_g(F n - mu F v) (:mod:`vsa_cubebot_control.stiffness.conservative`).
    """
    cfg = config if config is not None else load_design_config()
    task = cfg.task if points is None else replace(cfg.task, points=points)
    force = cfg.contact_force if contact_force is None else contact_force
    if isinstance(force, bool) or not isinstance(force, (int, float)) or not np.isfinite(force) or force < 0:
        raise InputError('contact_force', force, 'a finite force >= 0 N')
    mu = cfg.friction if friction is None else friction
    if isinstance(mu, bool) or not isinstance(mu, (int, float)) or not np.isfinite(mu) or mu < 0:
        raise InputError('friction', mu, 'a finite coefficient >= 0')
    if friction is not None and friction > 0 and force == 0:
        raise InputError('friction', friction, '0 when contact_force = 0 N (friction acts only with a contact '
                         'force; give --contact-force too)')
    bounds = cfg.bounds
    mods = modules if modules is not None else load_vsa_config(cfg.vsa_cube_path)
    check_bounds_deliverable(bounds, mods, cfg.source)
    chain = cfg.chain
    ik = circle_ik(chain, task)
    Jv = chain.position_jacobian(ik.q)
    sv = np.linalg.svd(Jv, compute_uv=False)[:, -1]
    bad = np.flatnonzero(sv < JACOBIAN_TOL)
    if bad.size:
        k = int(bad[0])
        raise SingularityError(f'circle point {k}: position Jacobian rank-deficient (smallest singular '
                               f'value {sv[k]:.3g} m/rad < {JACOBIAN_TOL:g})')
    unit = optimal_sigma(cfg.sigma_ratio, task.normal, 1.0)
    K_unit = congruence(Jv, unit)
    x_ct = solve_exact(K_unit, bounds)
    sigma_min = cfg.sigma_min if cfg.sigma_min > 0 else fit_sigma_scale(K_unit, x_ct)
    optimal_sigma(cfg.sigma_ratio, task.normal, sigma_min)   # validates the scale: finite Sigma_d or InputError
    sigma = unit * sigma_min
    if force > 0:
        H = chain.position_jacobian_derivative(ik.q)
        e1, e2, _ = task.basis()
        phase = 2.0 * np.pi * np.arange(task.points) / task.points
        v = -np.sin(phase)[:, None] * e1 + np.cos(phase)[:, None] * e2
        load = float(force) * (task.normal[None, :] - float(mu) * v)
        K_d = conservative_congruence(Jv, H, sigma, load)
        x = solve_exact(K_d, bounds)
    else:
        K_d = K_unit * sigma_min
        x = x_ct
    cost = stiffness_cost(x, K_d)
    obtuse = np.flatnonzero(~np.isfinite(cost))
    if obtuse.size:   # only with the conservative option: the load dominates Sigma_d
        k = int(obtuse[0])
        raise InputError('contact_force', float(force), f'a load for which some feasible joint stiffness makes an '
                         f'angle below 90 deg with K_d (at circle point {k} every one is obtuse, F = inf)',
                         f'friction {float(mu)!r}, sigma_min {float(sigma_min):.6g} N/m')
    preset, preset_clamped = joint_presets(x, mods)
    return CircleDesign(joint_names=chain.joint_names, t=ik.t, q=ik.q, positions=ik.positions,
                        tool_z=ik.tool_z, residuals=ik.residuals, sigma=sigma,
                        sigma_min=float(sigma_min), contact_force=float(force), friction=float(mu),
                        K_d=K_d, stiffness=x,
                        cost=cost, angle=stiffness_angle(x, K_d),
                        pattern=bound_pattern(x, bounds), bounds=bounds,
                        preset=preset, preset_clamped=preset_clamped)


def check_bounds_deliverable(bounds: StiffnessBounds, modules: VsaCubeConfig, source: str) -> None:
    """Raise :class:`ConfigError` unless every joint's stiffness bounds (Nm/rad) lie inside the usable
    range of the module at that joint (``joint_module_ids``), so that the optimiser never plans a
    stiffness the preset lookup would have to clamp. Narrower bounds are allowed."""
    specs = modules.joint_modules()
    if len(specs) != bounds.n:
        raise InputError('vsa_cube.joint_module_ids', [m.device_id for m in specs],
                         f'{bounds.n} module ids, one per joint of the arm ({modules.source})')
    tol = PresetLookup.BOUND_TOL
    for i, spec in enumerate(specs):
        lo, hi = float(bounds.lower[i]), float(bounds.upper[i])
        if lo < spec.usable_min * (1.0 - tol) or hi > spec.usable_max * (1.0 + tol):
            raise ConfigError(source, f'joint {i + 1} stiffness bounds {lo!r}..{hi!r} Nm/rad lie outside the usable '
                                      f'range {spec.usable_min!r}..{spec.usable_max!r} Nm/rad of its module (id '
                                      f'{spec.device_id}, type {spec.type_name}, {modules.source}); allowed: bounds '
                                      'inside that range, so that every planned stiffness has a preset')


def joint_presets(stiffness: np.ndarray, modules: VsaCubeConfig) -> tuple:
    """Presets (rad, (N, n)) and clamped flags ((N, n)) for joint stiffness (Nm/rad, (N, n))."""
    specs = modules.joint_modules()
    if len(specs) != stiffness.shape[1]:
        raise InputError('vsa_cube.joint_module_ids', [m.device_id for m in specs],
                         f'{stiffness.shape[1]} module ids, one per joint of the arm ({modules.source})')
    preset = np.empty(stiffness.shape)
    clamped = np.zeros(stiffness.shape, dtype=bool)
    for i, spec in enumerate(specs):
        result = spec.lookup.preset(stiffness[:, i])
        preset[:, i] = result.preset
        clamped[:, i] = result.clamped
    return preset, clamped


def pattern_text(design: CircleDesign) -> str:
    """One line: each joint's bound ('min', 'max', 'free' or 'mixed') over the whole trajectory."""
    words = []
    for i, name in enumerate(design.joint_names):
        kinds = sorted(set(design.pattern[:, i]))
        words.append(f'{name}={kinds[0] if len(kinds) == 1 else "mixed(" + "/".join(kinds) + ")"}')
    return ', '.join(words)


def paper_pattern_cost(design: CircleDesign) -> Dict[str, np.ndarray]:
    """Angle (rad, (N,)) of the paper's setting (joints 1, 3 at b_l; 2, 4 at b_u) vs ours."""
    lo, hi = design.bounds.lower, design.bounds.upper
    if design.bounds.n != 4:
        raise InputError('bounds', design.bounds.n, '4 joints (the paper\'s pattern is for the 4-DOF arm)')
    paper = np.tile(np.array([lo[0], hi[1], lo[2], hi[3]]), (len(design.t), 1))
    return {'paper': stiffness_angle(paper, design.K_d), 'exact': design.angle,
            'paper_cost': stiffness_cost(paper, design.K_d), 'exact_cost': design.cost}


def conservative_effect(config: Optional[DesignConfig] = None, forces: Sequence[float] = (1.0, 2.0, 5.0),
                        points: Optional[int] = None, friction: float = 0.0) -> List[Dict[str, Any]]:
    """How the conservative CT changes the design for a few contact forces (N), one row each:
    largest absolute / relative change of the joint stiffness, the bound pattern, and the mean
    angle between the plain-CT optimum and the CCT target."""
    cfg = config if config is not None else load_design_config()
    base = design_circle(cfg, points=points, contact_force=0.0)
    rows = []
    for f in forces:
        d = design_circle(replace(cfg, sigma_min=base.sigma_min), points=points, contact_force=float(f),
                          friction=friction)
        change = d.stiffness - base.stiffness
        rows.append({'force_n': float(f), 'friction': float(friction), 'max_abs_change': float(np.abs(change).max()),
                     'max_rel_change': float(np.abs(change / base.stiffness).max()),
                     'pattern': pattern_text(d), 'sigma_min_n_per_m': d.sigma_min,
                     'mean_angle_deg_ct_solution_vs_cct_target': float(np.degrees(
                         stiffness_angle(base.stiffness, d.K_d)).mean()),
                     'mean_angle_deg_cct_solution': float(np.degrees(d.angle).mean()),
                     'per_joint_max_abs_change': np.abs(change).max(axis=0).tolist()})
    return rows


#: Objectives of the joint-stiffness design: seed 000's eq. (20) (default) or the drawing error.
OBJECTIVES = ('sec_beta', 'drawing_error')


def with_objective(design: CircleDesign, chain: Any, objective: str, model: Any = None,
                   modules: Optional[VsaCubeConfig] = None, conservative: bool = False) -> CircleDesign:
    """``design`` (planned for the DH ``chain``) with its joint stiffness chosen by ``objective``
    (:data:`OBJECTIVES`).

    ``drawing_error``: the minimiser of the expected squared in-plane pen deflection
    (:func:`..stiffness.trajectory.drawing_error_joint_stiffness`) with ``model`` (a
    :class:`..design_setup.DrawingModel`, default: the installed configs); presets looked up again,
    ``cost`` = that expectation per point (m^2), ``extra`` holds the KKT residual and the objective.
    ``sec_beta`` returns ``design`` unchanged."""
    if objective not in OBJECTIVES:
        raise InputError('objective', objective, ' | '.join(OBJECTIVES))
    if objective == 'sec_beta':
        return design
    if design.contact_force > 0:
        raise InputError('contact_force', design.contact_force, '0 N with objective drawing_error (its '
                         'conservative option takes the model\'s own contact force: conservative=True)')
    m = model if model is not None else load_drawing_model()
    plan = drawing_error_joint_stiffness(chain, design.q, design.tool_z, design.bounds, m.loads, m.pen_radius,
                                         m.links, m.gravity, m.spring_a, conservative=conservative)
    mods = modules if modules is not None else load_vsa_config()
    preset, clamped = joint_presets(plan.stiffness, mods)
    extra = dict(design.extra, objective='drawing_error', kkt_residual=float(plan.kkt.max()),
                 expected_error_mm2=float(plan.expected_error.mean() * 1e6), conservative=bool(conservative))
    return replace(design, stiffness=plan.stiffness, cost=plan.expected_error, angle=stiffness_angle(plan.stiffness,
                   design.K_d), pattern=bound_pattern(plan.stiffness, design.bounds), preset=preset,
                   preset_clamped=clamped, extra=extra)
