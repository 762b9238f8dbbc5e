"""``servo_markers``: RViz / Foxglove markers of the Cartesian stiffness servo (seed 001; thin node).

Subscribes the servo's ``~/target_pose``, ``~/target_stiffness``, ``~/commanded_wrench`` and
``~/current_pose`` (servo node name: parameter ``servo``, default ``cartesian_stiffness_servo``)
and publishes ``/servo_markers/markers`` (visualization_msgs/MarkerArray, ``QoS.STREAM``, at most
``publish_rate_hz`` per second of the servo's stamps), frame = the target's ``header.frame_id``
(``reference_frame`` of the servo, ``base_link`` when empty):

- ns ``target_pose`` ids 0, 1, 2: ARROWs along the target's x (red), y (green), z (blue) axes,
  ``axis_length_mm`` long;
- ns ``commanded_stiffness`` id 0: the ellipsoid of the translational 3x3 block of the commanded
  Kp at the target position (semi-axis = ``ellipsoid_scale_mm`` x sqrt(eigenvalue in N/m), see
  :func:`..viz.geometry.ellipsoid`), rotated into the reference frame when the servo's
  ``error_frame`` is ``tool``; Kp = the servo config's ``stiffness`` until a target stiffness arrives;
- ns ``commanded_wrench`` id 0: ARROW of the commanded force at the current tool position,
  ``force_scale_mm_per_n``; DELETE while the force is below 1e-3 N.
"""

import math
import sys
from typing import List, Optional

import numpy as np

from ..config_files import load_parameters, share_file
from ..errors import VsaCubebotError
from ..parameter_table import Param, ParameterTable
from ..servo.parameters import PARAMETERS as SERVO_PARAMETERS
from ..servo.servo import stiffness_matrix
from ..transport import QoS, Transport, run_node
from ..transport.parameter_table import declare_table
from ..transport.messages import Float64MultiArray, Header, MarkerArray, PoseStamped, WrenchStamped
from ..rotations import matrix_from_wxyz
from ._markers import arrow, color, delete, stiffness_ellipsoid
from ..topics import SERVO_MARKERS

NODE_NAME = 'servo_markers'
#: The node's parameters, the one source (msg_docs/parameters/servo_markers.md).
PARAMETERS = ParameterTable(NODE_NAME, (
    Param('servo', 'cartesian_stiffness_servo', 'servo node name (its topics and its section of servo_config)',
          read_only=True),
    Param('servo_config', '', "the servo's parameter file, for its stiffness, error_frame and reference_frame "
          "until its topics tell ('' = installed config/cartesian_stiffness_servo.yaml)", read_only=True),
    Param('publish_rate_hz', 20.0, 'markers per second of servo time', 'Hz', range=(0.0, 1e6), exclusive_min=True,
          read_only=True),
    Param('ellipsoid_scale_mm', 1.0, 'ellipsoid semi-axis = this x sqrt(stiffness eigenvalue in N/m)', 'mm',
          range=(0.0, 1e6), exclusive_min=True, read_only=True),
    Param('force_scale_mm_per_n', 2.0, 'commanded-force arrow length per newton', 'mm/N', range=(0.0, 1e6),
          exclusive_min=True, read_only=True),
    Param('axis_length_mm', 100.0, 'target-pose axis arrow length', 'mm', range=(0.0, 1e6), exclusive_min=True,
          read_only=True),
))
AXES = (color(0.9, 0.1, 0.1), color(0.1, 0.8, 0.1), color(0.1, 0.2, 0.9))
STIFFNESS = color(1.0, 0.55, 0.0, 0.4)
WRENCH = color(0.85, 0.0, 0.6, 1.0)


def _pose(msg: PoseStamped):
    p = msg.pose.position
    o = msg.pose.orientation
    return np.array([p.x, p.y, p.z]), matrix_from_wxyz((o.w, o.x, o.y, o.z))


class ServoMarkers:
    def __init__(self, transport: Transport) -> None:
        t = self.t = transport
        p = declare_table(t, PARAMETERS)
        servo = p['servo']
        servo_file = p['servo_config'] or str(share_file('config/cartesian_stiffness_servo.yaml'))
        servo_params = load_parameters(servo_file, servo)
        self._stiffness_matrix = stiffness_matrix
        # what the file does not set: the servo's own defaults (its table)
        self.K = stiffness_matrix(servo_params.get('stiffness', SERVO_PARAMETERS.default('stiffness')))
        self.error_frame = servo_params.get('error_frame', SERVO_PARAMETERS.default('error_frame'))
        self.rate = p['publish_rate_hz']
        self.scale = p['ellipsoid_scale_mm'] * 1e-3
        self.force_scale = p['force_scale_mm_per_n'] * 1e-3
        self.axis = p['axis_length_mm'] * 1e-3
        self.interval_ns = int(1e9 / self.rate) - 1000
        self.target = None
        self.frame = servo_params.get('reference_frame', SERVO_PARAMETERS.default('reference_frame')) or 'base_link'
        self.current = None
        self.last_ns: Optional[int] = None
        self.pub = t.create_publisher(MarkerArray, SERVO_MARKERS, QoS.STREAM)
        base = f'/{servo}'
        t.create_subscription(PoseStamped, f'{base}/target_pose', self._on_target, QoS.COMMAND)
        t.create_subscription(Float64MultiArray, f'{base}/target_stiffness', self._on_stiffness, QoS.COMMAND)
        t.create_subscription(PoseStamped, f'{base}/current_pose', self._on_current, QoS.STREAM)
        t.create_subscription(WrenchStamped, f'{base}/commanded_wrench', self._on_wrench, QoS.STREAM)

    def _on_target(self, msg: PoseStamped) -> None:
        try:
            self.target = _pose(msg)
        except VsaCubebotError as exc:
            self.t.logger.warning(f'rejected target pose: {exc}', throttle_duration_sec=1.0)
            return
        self.frame = msg.header.frame_id or self.frame

    def _on_stiffness(self, msg: Float64MultiArray) -> None:
        try:
            self.K = self._stiffness_matrix(list(msg.data))
        except VsaCubebotError as exc:
            self.t.logger.warning(f'rejected target stiffness: {exc}', throttle_duration_sec=1.0)

    def _on_current(self, msg: PoseStamped) -> None:
        try:
            self.current = _pose(msg)
        except VsaCubebotError:
            return
        if self.target is None:                 # no target yet: the servo holds the current pose
            self.target = self.current

    def _on_wrench(self, msg: WrenchStamped) -> None:
        stamp = msg.header.stamp
        ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        if self.last_ns is not None and self.last_ns <= ns < self.last_ns + self.interval_ns:
            return
        if self.current is None or self.target is None:
            return
        f = np.array([msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z])
        if not np.all(np.isfinite(f)):
            return
        self.last_ns = ns
        p, R = self.current
        tool = self.error_frame == 'tool'
        if tool:
            f = R @ f
        header = Header(stamp=stamp, frame_id=self.frame)
        tp, tR = self.target
        markers = [arrow(header, 'target_pose', i, tp, tp + self.axis * tR[:, i], 0.006, AXES[i]) for i in range(3)]
        Kt = self.K[:3, :3]
        if tool:
            Kt = R @ Kt @ R.T
        markers.append(stiffness_ellipsoid(header, 'commanded_stiffness', 0, tp, Kt, self.scale, STIFFNESS))
        if math.sqrt(float(f @ f)) > 1e-3:
            markers.append(arrow(header, 'commanded_wrench', 0, p, p + self.force_scale * f, 0.008, WRENCH))
        else:
            markers.append(delete(header, 'commanded_wrench', 0))
        self.pub.publish(MarkerArray(markers=markers))


def main(argv: Optional[List[str]] = None) -> int:
    return run_node(ServoMarkers, argv, 'servo_markers')


if __name__ == '__main__':
    sys.exit(main())
