"""``trajectory_planner``: circle parameters -> equilibrium joint trajectory (seed 000, closed-form IK).

Publishes (plan QoS: reliable, transient-local, keep-last 1, so late joiners get the plan):

- ``/circle/equilibrium_trajectory`` (trajectory_msgs/JointTrajectory): ``cube<i>_shaft_joint``,
  positions = equilibrium q (rad), ``time_from_start`` within one period;
- ``/circle/desired_path`` (nav_msgs/Path): desired pen-tip poses (m, base_link), pose stamps =
  time from the start of the period; orientation = the tool frame (DH frame 4);
- ``/diagnostics``: ``trajectory_planner: plan`` OK with the plan's figures, or ERROR with the
  reason the last request was refused.

Parameters: ``arm_config`` (string, '' = installed ``config/vsa_cubebot_arm.yaml``: DH chain and the
defaults of the circle) and ``circle.centre_mm``, ``circle.radius_mm``, ``circle.plane_normal``,
``circle.points``, ``circle.period_s``, ``circle.elbow``. Changing any ``circle.*`` parameter
re-plans; a change that gives no plan (unreachable, singular, malformed) is REJECTED with the
reason (``ros2 param set`` prints it), logged and reported on /diagnostics, and nothing new is
published: the last good plan stays latched for everyone downstream.
"""

import sys
from typing import Any, Dict, List, Optional

import numpy as np

from ..arm.circle import CircleTask, circle_ik
from ..errors import VsaCubebotError
from ..design_setup import load_design_config
from ..transport import QoS, Transport, run_node
from ..transport.messages import JointTrajectory, Path
from ..transport.parameter_table import Param, declare_table
from ._diagnostics import ERROR, OK, Diagnostics
from ._trajectory_msgs import path_msg, trajectory_msg
from ..topics import DESIRED_PATH, EQUILIBRIUM_TRAJECTORY

CIRCLE_KEYS = ('centre_mm', 'radius_mm', 'plane_normal', 'points', 'period_s', 'elbow')

_FROM_ARM = "arm_config's circle.{}"
#: The planner's parameters (declared from here); the ``circle.*`` ones take their defaults from the
#: arm config file it names, and CircleTask.from_parameters checks them (the reason is the refusal's).
PARAMETERS = (Param('arm_config', '', "arm / circle file ('' = installed config/vsa_cubebot_arm.yaml)",
                    read_only=True),
              Param('circle.centre_mm', None, 'circle centre p_c, base frame', 'mm', type='double_array',
                    default_from=_FROM_ARM.format('centre_mm')),
              Param('circle.radius_mm', None, 'circle radius', 'mm', type='double',
                    default_from=_FROM_ARM.format('radius_mm')),
              Param('circle.plane_normal', None, 'drawing-plane normal (the pen points along minus it)',
                    type='double_array', default_from=_FROM_ARM.format('plane_normal')),
              Param('circle.points', None, 'samples over one period (>= 2)', type='integer',
                    default_from=_FROM_ARM.format('points')),
              Param('circle.period_s', None, 'time for one circle', 's', type='double',
                    default_from=_FROM_ARM.format('period_s')),
              Param('circle.elbow', None, 'IK branch: +1 or -1 (side of the elbow, kept all along)', type='integer',
                    default_from=_FROM_ARM.format('elbow')))


class TrajectoryPlanner:
    """Plans on start and on every accepted change of a ``circle.*`` parameter."""

    def __init__(self, transport: Transport) -> None:
        self.t = transport
        arm_config = declare_table(transport, PARAMETERS[:1])['arm_config']
        cfg = load_design_config(arm_config or None)
        self.chain = cfg.chain
        task = cfg.task
        defaults = {'centre_mm': [float(v) for v in task.centre * 1e3], 'radius_mm': float(task.radius * 1e3),
                    'plane_normal': [float(v) for v in task.normal], 'points': int(task.points),
                    'period_s': float(task.period), 'elbow': int(task.elbow)}
        declared = declare_table(transport, PARAMETERS[1:], {f'circle.{k}': v for k, v in defaults.items()})
        self.circle: Dict[str, Any] = {key: declared[f'circle.{key}'] for key in CIRCLE_KEYS}
        self.traj_pub = transport.create_publisher(JointTrajectory, EQUILIBRIUM_TRAJECTORY, QoS.PLAN)
        self.path_pub = transport.create_publisher(Path, DESIRED_PATH, QoS.PLAN)
        self.diag = Diagnostics(transport, f'{transport.node_name}: plan')
        self.plans_published = 0
        transport.add_on_set_parameters_callback(self._on_set)
        try:
            self._publish(self._plan(self.circle))
        except VsaCubebotError as exc:
            self._refuse(str(exc))

    # ---- planning
    def _plan(self, circle: Dict[str, Any]):
        params = {f'circle.{k}': v for k, v in circle.items()}
        task = CircleTask.from_parameters(params, source='trajectory_planner parameters')
        ik = circle_ik(self.chain, task)
        if not np.all(np.isfinite(ik.q)):
            raise VsaCubebotError('circle IK gave non-finite joint angles')
        return task, ik

    def _publish(self, plan) -> None:
        task, ik = plan
        stamp = self.t.now_msg()
        T = self.chain.fk(ik.q)
        self.path_pub.publish(path_msg(ik.t, ik.positions, T[:, :3, :3], stamp))
        self.traj_pub.publish(trajectory_msg([*self.chain.joint_names], ik.t, ik.q, stamp))
        self.plans_published += 1
        self.t.logger.info(f'published plan {self.plans_published}: radius {task.radius * 1e3:g} mm, '
                           f'{task.points} points, period {task.period:g} s, max IK residual '
                           f'{ik.residuals.max():.2e} m')
        self.diag.set(OK, f'plan {self.plans_published} published',
                      {'radius_mm': task.radius * 1e3, 'centre_mm': (task.centre * 1e3).tolist(),
                       'points': task.points, 'period_s': task.period,
                       'max_ik_residual_m': float(ik.residuals.max())})

    def _refuse(self, reason: str) -> None:
        self.t.logger.error(f'no new plan (the last good plan stays): {reason}')
        self.diag.set(ERROR, f'no new plan: {reason}', {'plans_published': self.plans_published})

    def _on_set(self, changes: Dict[str, Any]):
        circle = dict(self.circle)
        touched = False
        for name, value in changes.items():
            if name.startswith('circle.') and name[len('circle.'):] in CIRCLE_KEYS:
                circle[name[len('circle.'):]] = value
                touched = True
        if not touched:
            return True, ''
        try:
            plan = self._plan(circle)
        except VsaCubebotError as exc:
            self._refuse(str(exc))
            return False, f'no plan for these parameters: {exc}'
        self.circle = circle
        self._publish(plan)
        return True, ''


def main(argv: Optional[List[str]] = None) -> int:
    return run_node(TrajectoryPlanner, argv, 'trajectory_planner')


if __name__ == '__main__':
    sys.exit(main())
