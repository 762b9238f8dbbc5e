"""Node ``cartesian_stiffness_servo``: the seed-001 Cartesian stiffness servo on ROS 2 topics.

Thin wiring of :class:`~vsa_cubebot_control.servo.servo.CartesianStiffnessServo` (all control,
validation, bumpless switching, limits and the fallback live there) to topics and parameters::

    python -m vsa_cubebot_control.nodes.cartesian_stiffness_servo [--transport dds|ros|auto]
        [--params-file config/cartesian_stiffness_servo.yaml] [--ros-args -p algorithm:=dynamic_damping]

Subscribes ``/joint_states`` (sensor_msgs/JointState, stream QoS; mapped by joint name, any
order, extra joints ignored), ``~/target_pose`` (geometry_msgs/PoseStamped, command QoS; frame
``reference_frame`` or empty) and ``~/target_stiffness`` (std_msgs/Float64MultiArray, 6 or 36
values; applied as a change of parameter ``stiffness``, so it is validated the same way).
Publishes ``/<controller_name>/commands`` (std_msgs/Float64MultiArray, joint torques in Nm in
the order of parameter ``joints``; command QoS), ``~/commanded_wrench`` (WrenchStamped,
Kp (x_d - x) in the error frame), ``~/current_pose`` (PoseStamped) and ``/diagnostics``.

Execution (parameter ``trigger``): ``joint_state`` (default) computes and publishes one command
per joint-state arrival (lowest latency; the sim publishes at 1 kHz; a backlog is skipped, the
newest state wins); a watchdog timer (period max(1/rate_hz, stale_timeout/10), 5 ms by default)
keeps commanding the fallback while joint states have stopped. ``timer`` computes at
``rate_hz`` from the latest joint state (a fixed-rate loop, e.g. the paper's 133 Hz).

Watchdog (as ros2_control's, on arrival time): no joint state received for ``stale_timeout``
-> fallback. A stamp is never trusted alone: a joint state stamped more than
``max_future_stamp`` ahead of this node's clock, or older than ``stale_timeout``, is rejected
and counted (diagnostics ``future_stamps``, ``old_stamps``, ``bad_messages``), so it cannot keep
the servo alive. Fallback also on NaN/inf in a position or velocity of the servo's joints (effort
and extra joints are not used), missing velocities, a non-physical state (beyond the URDF
position limits by ``position_margin`` or beyond ``velocity_factor`` x the URDF velocity limits),
or a failing law -> gravity compensation plus joint
damping only (the core's ``fallback``), reported on /diagnostics (level WARN) and in the log.
Published torques are always finite and within ``torque_limit`` (capped at the URDF effort limits
unless ``cap_torque_at_effort_limit`` is false).

Smooth commands, null-space stiffness and joint-limit avoidance (all off by default; the core's
command_filter.py, null_space.py, joint_limits.py): target and stiffness changes through a
first-order filter + rate limit (``target_*``, ``stiffness_*`` parameters), a dynamically consistent
null-space spring toward ``null_space_rest``, a repulsive torque within ``joint_limit_margin`` of the
URDF position limits.
Lifecycle (a managed node, :mod:`..transport.lifecycle_services`: ``~/change_state``,
``~/get_state``, ... and ``~/transition_event``, so ``ros2 lifecycle set /cartesian_stiffness_servo
activate`` works on both transports): unconfigured / finalized -> no torque command at all;
inactive -> gravity compensation + joint damping only (the core's ``hold``); ``activate`` ->
the target becomes the current pose and the stiffness ramps up over ``activation_ramp_s``
(smoothstep), blended from the hold torque (``activate`` fails, back to inactive, without a fresh
valid joint state); ``deactivate`` -> hold again. ``autostart`` (default true: the demo and the
launch files behave as before) configures at start and activates at the first valid joint state.
"""

import math
import sys
import threading
import time
from typing import Any, List, Mapping, Optional

import numpy as np

from ..errors import InputError, VsaCubebotError
from ..rotations import quaternion_xyzw
from ..arm_setup import load_arm
from ..servo.parameters import PARAMETERS
from ..servo.servo import CartesianStiffnessServo, JointStateMapper
from ..transport import QoS, SetParametersResult, Transport, run_node
from ..transport.lifecycle import INACTIVE
from ..transport.lifecycle_services import LifecycleInterface
from ..transport.parameter_table import declare_table
from ..transport.messages import DiagnosticArray, Float64MultiArray, JointState, MultiArrayLayout, PoseStamped, WrenchStamped
from ._diagnostics import ERROR, OK, WARN, single_status_array
from ._effort_commands import command_dimension, command_label
from ._realtime import freeze_startup_objects
from ..transport.fixed_cdr import JointStateArrays, decode_joint_state_arrays, stamped_doubles_bytes
from ..topics import DIAGNOSTICS, JOINT_STATES

NODE_NAME = 'cartesian_stiffness_servo'
#: The commanded wrench while not servoing (N, Nm).
_NO_WRENCH = (0.0,) * 6

#: Parameters forwarded to ``CartesianStiffnessServo.set_parameter``: every changeable one of the table.
CORE_PARAMETERS = tuple(PARAMETERS.names(read_only=False))


class CartesianStiffnessServoNode:
    """Parameters -> core, joint states -> ``step`` -> effort command; see the module docstring."""

    def __init__(self, transport: Transport) -> None:
        self.t = transport
        # the arm comes first: the table's default_from entries take their start values from its set-up
        head = declare_table(transport, [PARAMETERS['arm'], PARAMETERS['arm_config']])
        setup = load_arm(head['arm'], path=head['arm_config'] or None)
        robot = setup.robot
        self.n = n = robot.nv
        values = declare_table(transport, [p for p in PARAMETERS if p.name not in head], {
            'joints': list(robot.joint_names),
            'joint_damping': [float(v) for v in setup.joint_damping],
            'self_motion_stiffness': float(setup.self_motion_stiffness),
            'self_motion_damping': float(setup.self_motion_damping),
            'torque_limit': [float(v) for v in robot.effort_limit],
            'torque_rate_limit': float(setup.torque_rate_limit)})
        for name in PARAMETERS.names(read_only=True):       # an open range end ('> 0') the descriptor cannot say
            if PARAMETERS[name].range is not None:
                PARAMETERS.check(name, values[name])
        joints = values['joints']
        if len(joints) != n or len(set(joints)) != n:
            raise InputError('joints', joints, f'{n} distinct joint names')
        self.joints = list(joints)
        controller = values['controller_name']
        self.reference_frame = values['reference_frame']
        self.tool_frame = values['tool_frame']
        self.trigger = values['trigger']
        if self.trigger not in ('joint_state', 'timer'):
            raise InputError('trigger', self.trigger, "'joint_state' or 'timer'")
        rate = values['rate_hz']
        self.publish_divider = values['publish_divider']
        diag_rate = values['diagnostics_rate_hz']
        blend = values['blend_time']
        friction = values['friction_compensation']
        autostart = values['autostart']

        # an invalid start value raises InputError; run_node logs it and exits with status 2
        self.servo = CartesianStiffnessServo(robot, friction=setup.compensation if friction else None,
                                             blend_time=blend, fallback_damping=setup.joint_damping)
        self.servo.hold()                                      # nothing but gravity + damping until activated
        self._no_flags = self.servo.no_flags                   # (the core's shared all-False flags)
        for name in CORE_PARAMETERS:
            self._apply(name, values[name])
        transport.logger.info(f'servo cycle: {self.servo.kernel}')   # compiled / python (servo/kernel.py)
        self._lock = threading.Lock()
        transport.add_on_set_parameters_callback(self._on_set_parameters)

        # state
        self._q: Optional[np.ndarray] = None
        self._qdot: Optional[np.ndarray] = None
        self._state_stamp_ns = 0
        self._state_time = 0.0
        self._received_time = 0.0
        self._last_state_mono = -math.inf
        self.future_stamps = 0          # joint states rejected: stamped after now + max_future_stamp
        self.old_stamps = 0             # joint states rejected: stamped before now - stale_timeout
        self.cycles = 0
        self.fallback_cycles = 0
        self.bad_messages = 0
        self.clamped_cycles = 0
        self.saturated_cycles = 0
        self._last_problem = ''
        self._mode = 'waiting'
        self._cycle_s_max = 0.0           # the longest cycle so far (s; diagnostics say max_cycle_us)
        self._msg = Float64MultiArray(layout=MultiArrayLayout(dim=[command_dimension(n, 0)]), data=[0.0] * n)
        self._cmd_dim = self._msg.layout.dim[0]   # its label names each command's source stamp
        self._cycle_t0 = 0.0
        self._zero3 = np.zeros(3)
        self._stale_timeout = float(values['stale_timeout'])
        self._max_future_ns = int(float(values['max_future_stamp']) * 1e9)
        self.mapper = JointStateMapper(self.joints)

        self.cmd_pub = transport.create_publisher(Float64MultiArray, f'/{controller}/commands', QoS.COMMAND)
        self.wrench_pub = transport.create_publisher(WrenchStamped, '~/commanded_wrench', QoS.STREAM)
        self.pose_pub = transport.create_publisher(PoseStamped, '~/current_pose', QoS.STREAM)
        self.diag_pub = transport.create_publisher(DiagnosticArray, DIAGNOSTICS, QoS.STREAM)
        # reader depth 1: a backlog of joint states is skipped, the servo always uses the newest
        # (read straight into arrays: fixed_cdr's plain-layout decoder, no message objects per cycle)
        transport.create_subscription(JointState, JOINT_STATES, self._on_joint_state_arrays, QoS.LATEST,
                                      decode=decode_joint_state_arrays)
        transport.create_subscription(PoseStamped, '~/target_pose', self._on_target, QoS.COMMAND)
        transport.create_subscription(Float64MultiArray, '~/target_stiffness', self._on_stiffness, QoS.COMMAND)
        self.period = 1.0 / rate
        # trigger timer: the control period. trigger joint_state: a watchdog that only matters once
        # joint states stop, at stale_timeout / 10 (5 ms by default) but never faster than rate_hz,
        # so that it does not wake the process between joint states for nothing
        # (re-armed by every joint state, so that it never fires while they arrive)
        watchdog = self.period if self.trigger == 'timer' else max(self.period, self._stale_timeout / 10.0)
        self._watchdog = transport.create_timer(watchdog, self._on_timer)
        self._diagnostics_due = False
        transport.create_timer(1.0 / diag_rate, self._on_diagnostics_timer)
        self._commanding = False    # configured (inactive or active): torque commands go out
        self.lifecycle = LifecycleInterface(transport, {
            'configure': self._on_configure, 'activate': self._on_activate, 'deactivate': self._on_deactivate,
            'cleanup': self._on_cleanup, 'shutdown': self._on_cleanup, 'error': self._on_cleanup},
            on_state=lambda _state: self.publish_diagnostics())
        self._autostart_pending = bool(autostart)
        if autostart:
            self.lifecycle.trigger('configure')
        freeze_startup_objects()    # no multi-ms full GC pauses in the 1 kHz loop

    # ------------------------------------------------------------ lifecycle
    def _on_configure(self, _previous: int) -> bool:
        with self._lock:
            self.servo.hold()
        self._commanding = True
        return True

    def _activation_problem(self) -> str:
        """Why the servo cannot take the current pose as its target now ('' if it can)."""
        if self._q is None:
            return 'no joint state received yet on /joint_states'
        age = time.monotonic() - self._last_state_mono
        if age > self._stale_timeout:
            return f'the last joint state arrived {age:.3f} s ago (stale_timeout {self._stale_timeout:g} s)'
        if self.servo.status.mode == 'fallback':
            return self.servo.status.reason
        return ''

    def _on_activate(self, _previous: int) -> bool:
        problem = self._activation_problem()
        if problem:
            self.t.logger.error(f'activate refused: {problem}')
            return False
        with self._lock:
            self.servo.activate()
        return True

    def _on_deactivate(self, _previous: int) -> bool:
        with self._lock:
            self.servo.deactivate()                # hold, through deactivation_ramp_s
        return True

    def _on_cleanup(self, _previous: int) -> bool:
        """cleanup, shutdown and error processing: stop commanding (no torque at all)."""
        self._commanding = False
        self._autostart_pending = False
        with self._lock:
            self.servo.hold()
        return True

    # ------------------------------------------------------------ parameters
    def _apply(self, name: str, value: Any) -> None:
        if name == 'self_motion_target' and (value is None or not math.isfinite(float(value))):
            return                                             # NaN: keep holding the current elbow angle
        self.servo.set_parameter(name, value)
        if name in ('torque_limit', 'cap_torque_at_effort_limit') and self.servo.torque_limit_capped.any():
            capped = [j for j, c in zip(self.joints, self.servo.torque_limit_capped) if c]
            self.t.logger.warning('torque_limit capped at the URDF effort limits for ' + ', '.join(capped))
        if name == 'stale_timeout':                            # only once the core has accepted it
            self._stale_timeout = float(value)
        elif name == 'max_future_stamp':
            self._max_future_ns = int(float(value) * 1e9)

    def _on_set_parameters(self, changes: Mapping[str, Any]) -> SetParametersResult:
        """Apply core parameters atomically; a rejection restores the old values and gives the reason."""
        applied: List[str] = []
        with self._lock:
            for name, value in changes.items():
                if name not in CORE_PARAMETERS:
                    continue
                try:
                    self._apply(name, value)
                    applied.append(name)
                except InputError as exc:
                    for done in applied:
                        self._apply(done, self.t.get_parameter(done))
                    return SetParametersResult(False, str(exc))
        if applied:
            self.t.logger.info('parameters changed: ' + ', '.join(f'{k}={changes[k]!r}' for k in applied))
        return SetParametersResult(True)

    # ------------------------------------------------------------ inputs
    def _bad_input(self, what: str, exc: Exception) -> None:
        self.bad_messages += 1
        self._last_problem = f'{what}: {exc}'
        self.t.logger.warning(f'ignored {what}: {exc}', throttle_duration_sec=1.0, throttle_key=what)

    def _on_joint_state(self, msg: JointState) -> None:
        """One joint-state message object (the subscription delivers arrays: :meth:`_on_joint_state_arrays`)."""
        stamp = msg.header.stamp
        self._on_joint_state_arrays(JointStateArrays(int(stamp.sec), int(stamp.nanosec), msg.name, msg.position,
                                                     msg.velocity))

    def _on_joint_state_arrays(self, msg: JointStateArrays) -> None:
        """A joint state (stamp, names, positions rad, velocities rad/s) -> checks, then a cycle."""
        ns = msg.sec * 1_000_000_000 + msg.nanosec
        now_ns = self.t.now_ns()
        if ns:   # a stamp is checked against our clock; the watchdog itself runs on arrival time
            if ns - now_ns > self._max_future_ns:
                self.future_stamps += 1
                self._bad_input('joint state', InputError('joint_states.header.stamp', f'{(ns - now_ns) * 1e-9:.3f} s '
                                                          'ahead of this node\'s clock', 'a stamp at most '
                                                          f'{self._max_future_ns * 1e-9:g} s ahead (max_future_stamp)'))
                return
            if (now_ns - ns) * 1e-9 > self._stale_timeout:
                self.old_stamps += 1
                self._bad_input('joint state', InputError('joint_states.header.stamp', f'{(now_ns - ns) * 1e-9:.3f} s '
                                                          'old', f'at most stale_timeout = {self._stale_timeout:g} s'))
                return
        else:
            ns = now_ns
        try:
            self._q, self._qdot = self.mapper.map(msg.name, msg.position, msg.velocity)
        except InputError as exc:
            self._bad_input('joint state', exc)
            return
        self._state_stamp_ns = ns
        self._state_time = ns * 1e-9
        # the arrival time is this cycle's time too (one clock read: the cycle starts now)
        self._received_time = now = now_ns * 1e-9
        if self.trigger != 'joint_state':
            self._last_state_mono = time.monotonic()
            return
        # the command first: what does not change it (the watchdog's clock and timer) comes after the write
        commanded = self._command(now)
        self._last_state_mono = time.monotonic()
        self._watchdog.reset()
        if commanded:
            self._after_command()

    def _on_target(self, msg: PoseStamped) -> None:
        frame = msg.header.frame_id
        if frame not in ('', self.reference_frame):
            self._bad_input('target pose', InputError('target_pose.header.frame_id', frame,
                                                      f"'{self.reference_frame}' or ''"))
            return
        p, o = msg.pose.position, msg.pose.orientation
        try:
            with self._lock:
                self.servo.set_target_ros([p.x, p.y, p.z], [o.x, o.y, o.z, o.w])
        except InputError as exc:
            self._bad_input('target pose', exc)

    def _on_stiffness(self, msg: Float64MultiArray) -> None:
        result = self.t.set_parameters({'stiffness': [float(v) for v in msg.data]})
        if not result.successful:
            self._bad_input('target stiffness', VsaCubebotError(result.reason))

    # ------------------------------------------------------------ cycle
    def _on_timer(self) -> None:
        if self._q is None:
            return
        # joint_state trigger: the watchdog commands (the fallback) only while joint states have stopped
        if not self._states_drive_the_loop():
            self._cycle()

    def _states_drive_the_loop(self) -> bool:
        """Trigger joint_state and the last joint state arrived within stale_timeout."""
        return self.trigger == 'joint_state' and time.monotonic() - self._last_state_mono <= self._stale_timeout

    def _on_diagnostics_timer(self) -> None:
        # while joint states drive the loop, publish right after the next command (in the slack
        # before the following joint state), never between a joint state and its command
        if self._states_drive_the_loop():
            self._diagnostics_due = True
        else:
            self.publish_diagnostics()

    def _cycle(self) -> None:
        if self._command():
            self._after_command()

    def _command(self, now: Optional[float] = None) -> bool:
        """The critical path of a cycle at time ``now`` (s; default the clock's): step the servo, write the
        command; True if one went out."""
        if not self._commanding:                  # unconfigured / finalized: no torque command at all
            return False
        self._cycle_t0 = time.perf_counter()
        if now is None:
            now = self.t.now()
        with self._lock:
            tau = self.servo.step(self._q, self._qdot, now, self._state_time, self._received_time)
        data = tau.tolist()
        if not math.isfinite(sum(data)):          # the core guarantees this; never publish a NaN / inf
            return False
        msg = self._msg
        self._cmd_dim.label = command_label(self._state_stamp_ns)
        msg.data = data
        self.cmd_pub.publish(msg)
        return True

    def _after_command(self) -> None:
        """A cycle's bookkeeping, after its command is out: counters, mode changes, feedback, diagnostics."""
        self.cycles += 1
        status = self.servo.status                # (read without the lock: only this thread steps the servo)
        # (saturated is the core's shared all-False no_flags unless a joint saturated)
        if (status.mode != 'servo' or self._mode != 'servo' or status.error_clamped
                or status.saturated is not self._no_flags or self._autostart_pending):
            self._unusual_cycle(status)
        if self.cycles % self.publish_divider == 0:
            self._publish_feedback(status.mode == 'servo')
        if self._diagnostics_due:
            self.publish_diagnostics()
        dt = time.perf_counter() - self._cycle_t0
        if dt > self._cycle_s_max:
            self._cycle_s_max = dt

    def _unusual_cycle(self, status) -> None:
        """The bookkeeping of a cycle that is not an ordinary servo cycle like the last one: a clamped error,
        a saturated joint, a fallback or held cycle, a mode change, autostart's first accepted joint state."""
        mode = status.mode
        self.clamped_cycles += status.error_clamped
        flags = status.saturated
        if flags is not self._no_flags and flags.any():
            self.saturated_cycles += 1
        if mode == 'fallback':
            self.fallback_cycles += 1
        if mode != self._mode:
            self._mode = mode
            if mode == 'fallback':
                self.t.logger.warning(f'fallback to gravity compensation + joint damping: {status.reason}',
                                      throttle_duration_sec=1.0)
            elif mode == 'inactive':
                self.t.logger.info('inactive: holding with gravity compensation + joint damping',
                                   throttle_duration_sec=1.0)
            else:
                self.t.logger.info(f'servoing with {status.algorithm}', throttle_duration_sec=1.0)
            self.publish_diagnostics()
        if self._autostart_pending and mode == 'inactive' and self.lifecycle.state == INACTIVE:
            self._autostart_pending = False       # the first joint state the servo accepted: activate
            self.lifecycle.trigger('activate')

    def _publish_feedback(self, servoing: bool) -> None:
        """~/current_pose and ~/commanded_wrench (stamped with the joint state's stamp), written as
        fixed_cdr's bytes of the PoseStamped and WrenchStamped without building the messages; each only
        while a reader is matched (both are volatile: a reader that matches later misses nothing)."""
        sec, nanosec = divmod(self._state_stamp_ns, 1_000_000_000)
        if self.pose_pub.get_subscription_count():
            p, R = self.servo.current_pose()
            qx, qy, qz, qw = quaternion_xyzw(R)     # (= servo.quaternion('xyzw'), without its arrays)
            x, y, z = p.tolist()
            self.pose_pub.publish_serialized(stamped_doubles_bytes(sec, nanosec, self.reference_frame,
                                                                   (x, y, z, qx, qy, qz, qw)))
        if self.wrench_pub.get_subscription_count():
            frame = self.reference_frame if self.servo.error_frame == 'world' else self.tool_frame
            self.wrench_pub.publish_serialized(stamped_doubles_bytes(
                sec, nanosec, frame, self.servo.wrench.tolist() if servoing else _NO_WRENCH))

    def publish_diagnostics(self) -> None:
        """One DiagnosticStatus: mode (servo / fallback / waiting), reason, counters."""
        self._diagnostics_due = False
        st = self.servo.status
        lifecycle = self.lifecycle.label if hasattr(self, 'lifecycle') else 'unconfigured'
        if not self._commanding:
            level, message = WARN, f'{lifecycle}: no torque commands (ros2 lifecycle set ... configure)'
        elif self._q is None:
            level, message = WARN, 'waiting for joint states on /joint_states'
        elif st.mode == 'inactive' or lifecycle == 'inactive':
            level, message = OK, 'inactive: holding with gravity compensation + joint damping'
        elif st.mode == 'fallback':
            level, message = WARN, f'fallback (gravity compensation + joint damping): {st.reason}'
        elif st.mode == 'servo':
            level, message = OK, f'servoing ({st.algorithm})'
        else:
            level, message = ERROR, f'unexpected mode {st.mode}'
        values = [('mode', 'waiting' if self._q is None else st.mode), ('lifecycle', lifecycle),
                  ('stiffness_scale', f'{self.servo.stiffness_scale:.3f}'), ('reason', st.reason),
                  ('algorithm', st.algorithm), ('blending', st.blending), ('error_clamped', st.error_clamped),
                  ('saturated_joints', ' '.join(j for j, s in zip(self.joints, st.saturated) if s)),
                  ('rate_limited_joints', ' '.join(j for j, s in zip(self.joints, st.rate_limited) if s)),
                  ('joint_limit_joints', ' '.join(j for j, s in zip(self.joints, st.joint_limits) if s)),
                  ('null_space_dropped_cycles', self.servo.null_space_drops),
                  ('filtering', ' '.join(w for w, on in (('target', self.servo.command_filter.p_c is not None),
                                                         ('stiffness', self.servo.command_filter.K_c is not None))
                                         if on)),
                  ('cycles', self.cycles), ('fallback_cycles', self.fallback_cycles),
                  ('clamped_cycles', self.clamped_cycles), ('saturated_cycles', self.saturated_cycles),
                  ('bad_messages', self.bad_messages), ('future_stamps', self.future_stamps),
                  ('old_stamps', self.old_stamps), ('malformed_samples', self.t.malformed_samples),
                  ('last_problem', self._last_problem),
                  ('max_cycle_us', f'{self._cycle_s_max * 1e6:.0f}'), ('trigger', self.trigger)]
        self.diag_pub.publish(single_status_array(self.t.now_msg(), self.t.fully_qualified_name.lstrip('/'),
                                               level, message, values, hardware_id=self.servo.robot.name))


def main(argv: Optional[List[str]] = None) -> int:
    return run_node(CartesianStiffnessServoNode, argv, NODE_NAME)


if __name__ == '__main__':
    sys.exit(main())
