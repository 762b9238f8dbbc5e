"""``stiffness_optimizer``: equilibrium trajectory -> optimal joint stiffness trajectory (seed 000 sec. III-IV).

Subscribes ``/circle/equilibrium_trajectory`` (plan QoS; ``cube<i>_shaft_joint``, rad) and
publishes ``/circle/stiffness_trajectory`` (plan QoS): joint names = the 4 shaft joints then the 4
``cube<i>_stiffness_virtual_joint``, positions = [q (rad)..., stiffness (Nm/rad)...], same times.
The stiffness at each point minimises, within the module bounds, ``objective``: ``sec_beta``
(default, the paper's: F(x) of eq. (20), :func:`..stiffness.trajectory.optimal_joint_stiffness`)
or ``drawing_error`` (the expected squared in-plane pen deflection under the random drawing loads,
:func:`..stiffness.trajectory.drawing_error_joint_stiffness`; its load statistics, masses and pen
from ``world_config`` and the springs from ``vsa_config``).

Parameters: ``arm_config`` ('' = installed ``config/vsa_cubebot_arm.yaml``: chain, bounds from
``config/vsa_cube.yaml``, and defaults of the others), ``plane_normal`` (drawing-plane normal, base
frame; must match the planner's ``circle.plane_normal``), ``sigma_ratio`` (sigma_max/sigma_min > 1),
``sigma_min_n_per_m`` (0 = fitted), ``objective`` (``sec_beta`` | ``drawing_error``),
``world_config`` / ``vsa_config`` ('' = installed ``config/vsa_cube_sim.yaml`` / ``config/vsa_cube.yaml``;
read at start). A change of the others re-optimises the last good input; an unknown objective is
refused (at start: exit 2; at run time: the change is rejected with the reason).

Bad input (wrong joint names, wrong-length points, NaN, non-increasing times, fewer than 2 points)
is rejected with an ERROR on /diagnostics and a rate-limited log line; nothing is forwarded and
the last good output stays latched.
"""

import sys
from typing import Any, Dict, List, Optional

import numpy as np

from ..errors import VsaCubebotError
from ..design_setup import load_design_config, load_drawing_model
from ..stiffness.trajectory import drawing_error_joint_stiffness, optimal_joint_stiffness
from ..transport import QoS, Transport, run_node
from ..transport.messages import JointTrajectory
from ..transport.parameter_table import Param, declare_table
from ._diagnostics import OK, Diagnostics
from ._joint_names import stiffness_names
from ._trajectory_msgs import parse_trajectory, trajectory_msg
from ..topics import EQUILIBRIUM_TRAJECTORY, STIFFNESS_TRAJECTORY

#: Values of the ``objective`` parameter: seed 000's eq. (20) (default) or the drawing error.
OBJECTIVES = ('sec_beta', 'drawing_error')


def check_objective(value: Any) -> str:
    """``value`` if it names an objective, else :class:`VsaCubebotError` naming the allowed ones."""
    if value not in OBJECTIVES:
        raise VsaCubebotError(f'objective {value!r}: allowed {" | ".join(OBJECTIVES)}')
    return value


#: Parameters with fixed defaults (declared from here); ``plane_normal``, ``sigma_ratio`` and
#: ``sigma_min_n_per_m`` take their defaults from the arm config file it names.
PARAMETERS = (Param('arm_config', '', "arm / circle / design file ('' = installed config/vsa_cubebot_arm.yaml)",
                    read_only=True),
              Param('objective', 'sec_beta', 'joint-stiffness objective: sec_beta (seed 000 eq. (20)) | drawing_error '
                    '(expected squared in-plane pen deflection, doc/stiffness_design.md)'),
              Param('world_config', '', "drawing_error: simulated world whose surface statistics, friction, "
                    "gravity and pen it assumes (the link masses: arm_config) ('' = installed config/vsa_cube_sim.yaml)", read_only=True),
              Param('vsa_config', '', "drawing_error: module springs ('' = installed config/vsa_cube.yaml)",
                    read_only=True),
              Param('plane_normal', None, 'drawing-plane normal (must match trajectory_planner circle.plane_normal)',
                    type='double_array', default_from="arm_config's circle.plane_normal"),
              Param('sigma_ratio', None, 'sigma_max / sigma_min of Sigma_d (eq. (17)), > 1', type='double',
                    default_from="arm_config's stiffness_design.sigma_ratio"),
              Param('sigma_min_n_per_m', None, 'free scale of eq. (17); 0 = fitted to the feasible optimum', 'N/m',
                    type='double', default_from="arm_config's stiffness_design.sigma_min_n_per_m"))


#: Largest |joint angle| (rad) accepted in a plan: the planner's IK gives angles within one turn.
MAX_JOINT_ANGLE = 2.0 * np.pi


class StiffnessOptimizer:
    def __init__(self, transport: Transport) -> None:
        self.t = transport
        table = declare_table(transport, PARAMETERS[:1])
        cfg = load_design_config(table['arm_config'] or None)
        self.chain = cfg.chain
        self.names = list(self.chain.joint_names)
        self.bounds = cfg.bounds
        table.update(declare_table(transport, PARAMETERS[1:], {
            'plane_normal': [float(v) for v in cfg.task.normal], 'sigma_ratio': float(cfg.sigma_ratio),
            'sigma_min_n_per_m': float(cfg.sigma_min)}))
        self.normal = np.array(table['plane_normal'])
        self.sigma_ratio = table['sigma_ratio']
        self.sigma_min = table['sigma_min_n_per_m']
        self.objective = check_objective(table['objective'])
        self.model = load_drawing_model(table['world_config'] or None, table['vsa_config'] or None,
                                        arm_config=table['arm_config'] or None)
        self.pub = transport.create_publisher(JointTrajectory, STIFFNESS_TRAJECTORY, QoS.PLAN)
        self.diag = Diagnostics(transport, f'{transport.node_name}: stiffness')
        self.diag.set(OK, 'waiting for an equilibrium trajectory')
        self.last_input = None
        self.outputs = 0
        transport.add_on_set_parameters_callback(self._on_set)
        transport.create_subscription(JointTrajectory, EQUILIBRIUM_TRAJECTORY, self._on_trajectory, QoS.PLAN)

    def _optimise(self, t: np.ndarray, q: np.ndarray, normal, ratio: float, sigma_min: float,
                  objective: Optional[str] = None):
        plan = optimal_joint_stiffness(self.chain, q, normal, ratio, self.bounds, sigma_min)
        if (objective or self.objective) == 'drawing_error':
            m = self.model
            de = drawing_error_joint_stiffness(self.chain, q, normal, self.bounds, m.loads, m.pen_radius, m.links,
                                               m.gravity, m.spring_a)
            plan = (plan, de)
            x = de.stiffness
        else:
            x = plan.stiffness
        if not np.all(np.isfinite(x)):
            raise VsaCubebotError('optimiser returned non-finite stiffness')
        return plan, np.clip(x, self.bounds.lower, self.bounds.upper)

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        try:
            t, q = parse_trajectory(msg, self.names, 'equilibrium trajectory')
            if not np.all(np.abs(q) <= MAX_JOINT_ANGLE):
                k, j = np.argwhere(~(np.abs(q) <= MAX_JOINT_ANGLE))[0]
                raise VsaCubebotError(f'equilibrium trajectory point {int(k)} {self.names[int(j)]}: {q[k, j]:.6g} rad '
                                      f'outside +-2 pi (a revolute joint angle, as the planner gives it)')
            result = self._optimise(t, q, self.normal, self.sigma_ratio, self.sigma_min)
        except VsaCubebotError as exc:
            self.diag.reject('equilibrium trajectory', str(exc))
            return
        self.last_input = (t, q)
        self._publish(t, q, *result)

    def _publish(self, t, q, plan, x) -> None:
        de = None
        if isinstance(plan, tuple):
            plan, de = plan
        names = self.names + stiffness_names(len(self.names))
        self.pub.publish(trajectory_msg(names, t, np.hstack([q, x]), self.t.now_msg()))
        self.outputs += 1
        lo = np.isclose(x, self.bounds.lower)
        hi = np.isclose(x, self.bounds.upper)
        pattern = ['min' if lo[:, i].all() else 'max' if hi[:, i].all() else 'mixed' for i in range(x.shape[1])]
        objective = 'drawing_error' if de is not None else 'sec_beta'
        extra = (f', expected drawing error {de.expected_error.mean() * 1e6:.3f} mm^2 (KKT residual '
                 f'{de.kkt.max():.1e})') if de is not None else f', mean angle to K_d {np.degrees(plan.angle).mean():.2f} deg'
        self.t.logger.info(f'stiffness trajectory {self.outputs} ({objective}): {len(t)} points, per joint {pattern}'
                           + extra)
        values = {'points': len(t), 'objective': objective, 'pattern': ' '.join(pattern),
                  'sigma_min_n_per_m': plan.sigma_min, 'mean_angle_deg': float(np.degrees(plan.angle).mean()),
                  'stiffness_min': x.min(axis=0).tolist(), 'stiffness_max': x.max(axis=0).tolist()}
        if de is not None:
            values.update({'expected_error_mm2': float(de.expected_error.mean() * 1e6),
                           'kkt_residual': float(de.kkt.max())})
        self.diag.set(OK, f'stiffness trajectory {self.outputs} published', values)

    def _on_set(self, changes: Dict[str, Any]):
        normal = np.array(changes.get('plane_normal', self.normal), dtype=float)
        ratio = changes.get('sigma_ratio', self.sigma_ratio)
        smin = changes.get('sigma_min_n_per_m', self.sigma_min)
        objective = changes.get('objective', self.objective)
        result = None
        try:
            check_objective(objective)
            if normal.shape != (3,) or not np.all(np.isfinite(normal)) or np.linalg.norm(normal) < 1e-12:
                raise VsaCubebotError(f'plane_normal {normal.tolist()}: need a finite non-zero 3-vector')
            if self.last_input is not None:
                result = self._optimise(*self.last_input, normal, ratio, smin, objective)
            else:
                optimal_joint_stiffness(self.chain, np.zeros((1, self.chain.n)) + 0.5, normal, ratio, self.bounds, smin)
        except VsaCubebotError as exc:
            return False, str(exc)
        self.normal, self.sigma_ratio, self.sigma_min, self.objective = normal, ratio, smin, objective
        if result is not None:
            self._publish(*self.last_input, *result)
        return True, ''


def main(argv: Optional[List[str]] = None) -> int:
    return run_node(StiffnessOptimizer, argv, 'stiffness_optimizer')


if __name__ == '__main__':
    sys.exit(main())
