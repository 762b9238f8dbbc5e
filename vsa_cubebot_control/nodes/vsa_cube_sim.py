"""``vsa_cube_sim``: the simulated VSA-Cube modules, arm, felt-tip pen and wavy surface (thin node).

The core is :class:`..sim.vsa_arm.VsaArmSim` (quasi-static compliant arm with contact, friction and
gravity, module servos). This node only wires it:

- subscribes ``/vsa_cubes/command`` (JointTrajectory, one point, command QoS: 4 shaft joints =
  equilibrium (rad), 4 ``cube<i>_stiffness_preset_virtual_joint`` = preset (rad)); the first
  command resets the arm at rest at that reference (the modules start where they are told);
- publishes ``/vsa_cube_sim/measurements`` (JointState: per answering module ``cube<i>_motor_1_joint``,
  ``cube<i>_motor_2_joint``, ``cube<i>_shaft_joint``; rad, rad/s, shaft effort Nm), ``/vsa_cube_sim/
  pen_tip`` (PointStamped: the pen's tool point, the felt-tip point on the pen axis that the plan
  commands; m, base_link; the same point the offline trials evaluate), ``/vsa_cube_sim/contact_wrench`` (WrenchStamped: force of the surface on the
  pen, N, and its moment about the tip centre, Nm, base_link), ``/vsa_cube_sim/in_contact`` (Bool),
  ``/diagnostics`` and, with ``publish_clock``, ``/clock`` (sim time, starts at 0);
- with ``publish_tf`` (default off), robot_state_publisher's topics from its own state
  (:class:`._robot_state.RobotStatePublishers`, the URDF ``urdf_file``): ``/robot_description``
  and ``/tf_static`` (latched, stamped sim time 0) at start, and with every pen tip one ``/tf``
  message of the simulated shaft angles q (all modules, answering or not: the true pose) at the
  pen tip's stamp, so the pen tip read from TF is the published one. This replaces a
  ``state_publisher`` on ``/joint_states`` in a simulated graph (the demo does so); on real
  modules ``state_publisher`` (or ROS 2's robot_state_publisher) does it from ``/joint_states``.

Stepping (``step_mode``): ``realtime`` steps at ``rate_hz`` x ``real_time_factor`` per wall second;
``lockstep`` steps once per command received (so a bridge on ``use_sim_time`` and this node advance
together, as fast as both can), and by itself after ``lockstep_timeout_s`` of wall time without a
command (a dead bridge does not freeze the world). With ``publish_clock`` (a sim-time graph, whose
bridge stamps each command with this clock) a command stamped before the current sim time was
computed for an earlier step (the bridge repeats its first reference until the clock moves): it
sets the references but takes no step, so each step answers the command of its own time however
the messages interleave (without this, the start-up repeats took 1-3 extra steps, varying from run
to run under load, and shifted the whole trial: MSE 6.33 vs 6.25 mm^2).

Faults: ``unresponsive_modules`` (1-based ids) stop answering after ``unresponsive_after_s`` of sim
time: they ignore new references (the core keeps their last one) and vanish from the measurements.
A malformed command (names, length, NaN) is rejected with a diagnostic and the last one is kept.
"""

import math
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import List, Optional

import numpy as np

from ..config_files import load_parameters, share_file
from ..design_setup import load_design_config
from ..errors import ConfigError, VsaCubebotError
from ..sim.vsa_arm import PlaneFrame
from ..parameter_table import Param, ParameterTable
from ..sim.world import CONFIG_FILE, NODE_NAME, WORLD_PARAMETERS, build_sim, world_config_from_parameters
from ..transport import QoS, Transport, run_node
from ..transport.parameter_table import declare_table
from ..transport.messages import (Bool, Clock, Header, JointState, JointTrajectory, Point, PointStamped,
                                  Vector3, Wrench, WrenchStamped)
from ..vsa.command_check import command_violation
from ..vsa.module_config import load_vsa_config
from ._diagnostics import OK, WARN, Diagnostics
from ._joint_names import module_state_names, preset_names, shaft_names
from ._robot_state import RobotStatePublishers, load_description
from ._stamps import stamp_ns, time_msg
from ._trajectory_msgs import FRAME_ID, name_order
from ..topics import CLOCK, CONTACT_WRENCH, IN_CONTACT, MODULE_COMMAND, MODULE_MEASUREMENTS, PEN_TIP



#: The node's parameters, the one source (msg_docs/parameters/vsa_cube_sim.md): the files, the world keys
#: of :data:`..sim.world.WORLD_PARAMETERS` (read at start; defaults: the world file's values), and the
#: stepping and fault-injection settings.
PARAMETERS = ParameterTable(NODE_NAME, (
    Param('world_config', '', "the simulated world ('' = installed config/vsa_cube_sim.yaml); its keys are the "
          'defaults of the world parameters below', read_only=True),
    Param('arm_config', '', "arm chain, drawing plane and link masses ('' = installed config/vsa_cubebot_arm.yaml)",
          read_only=True),
    Param('vsa_config', '', "the modules' springs and limits ('' = installed config/vsa_cube.yaml)", read_only=True),
) + tuple(replace(p, read_only=True) for p in WORLD_PARAMETERS) + (
    Param('step_mode', 'realtime', 'realtime (rate_hz x real_time_factor per wall second) or lockstep (one step '
          'per command; with publish_clock, per command stamped at the current sim time or later)', read_only=True),
    Param('real_time_factor', 1.0, 'realtime: sim seconds per wall second', range=(0.0, 1e6), exclusive_min=True,
          read_only=True),
    Param('publish_clock', False, 'publish /clock (sim time from 0; the others then use use_sim_time)',
          read_only=True),
    Param('lockstep_timeout_s', 0.5, 'lockstep: step anyway after this much wall time without a command', 's',
          range=(0.0, 3600.0)),
    Param('unresponsive_modules', [], 'fault injection: 1-based module ids that stop answering (0 = none)',
          type='integer_array'),
    Param('unresponsive_after_s', 0.0, '... from this sim time on', 's', range=(0.0, math.inf)),
    Param('publish_tf', False, 'publish /robot_description, /tf_static and, per pen tip, /tf of the simulated '
          "shaft angles (robot_state_publisher's topics; then run no state_publisher)", read_only=True),
    Param('urdf_file', 'config/urdf/vsa_cubebot.urdf', 'with publish_tf: the URDF, absolute or relative to the '
          'package share directory; its moving joints must include every cube<i>_shaft_joint', read_only=True),
))
WORLD_KEYS = tuple(p.name for p in WORLD_PARAMETERS)


def build_simulator(t: Transport):
    """Declare the world parameters on ``t`` and build the core.

    Every world key (:data:`..sim.world.WORLD_PARAMETERS`) is declared as a parameter with the value
    of the world file (``world_config``, '' = installed ``config/vsa_cube_sim.yaml``, node key
    ``vsa_cube_sim``) as default, so a parameter file / ``-p`` overrides any of them (e.g.
    ``reference_height_mm``); the arm chain, drawing plane and link masses come from ``arm_config``,
    the modules' springs from ``vsa_config``.
    """
    files = declare_table(t, [PARAMETERS[name] for name in ('world_config', 'arm_config', 'vsa_config')])
    world_file = files['world_config'] or str(share_file(CONFIG_FILE))
    cfg = load_design_config(files['arm_config'] or None)   # chain, plane, link inertia
    vsa = load_vsa_config(files['vsa_config'] or None)
    in_file = load_parameters(world_file, NODE_NAME)
    params = declare_table(t, [PARAMETERS[key] for key in WORLD_KEYS],
                           {key: in_file[key] for key in WORLD_KEYS if key in in_file})
    world = world_config_from_parameters(dict(in_file, **params), world_file, base_dir=Path(world_file).parent)
    plane = PlaneFrame.from_circle(cfg.task)
    sim = build_sim(world, cfg.chain, cfg.links, [s.params for s in vsa.joint_modules()], plane)
    return sim, plane, world


class VsaCubeSim:
    def __init__(self, transport: Transport) -> None:
        t = self.t = transport
        if getattr(t, 'use_sim_time', False):
            raise ConfigError('vsa_cube_sim use_sim_time', 'true: the simulator is the clock source; run it on wall time')
        self.sim, self.plane, self.world = build_simulator(t)
        self.n = self.sim.n
        specs = load_vsa_config(t.get_parameter('vsa_config') or None).joint_modules()
        self._limits = (np.array([s.position_limit for s in specs]), np.array([s.preset_limit for s in specs]))
        p = declare_table(t, [q for q in PARAMETERS if q.name not in WORLD_KEYS + ('world_config', 'arm_config',
                                                                                'vsa_config')])
        self.mode = p['step_mode']
        if self.mode not in ('realtime', 'lockstep'):
            raise ConfigError('vsa_cube_sim step_mode', f'{self.mode!r}: allowed realtime, lockstep')
        self.rtf = p['real_time_factor']
        self.publish_clock = p['publish_clock']
        self.lockstep_timeout = p['lockstep_timeout_s']
        self.faulty = [int(i) for i in p['unresponsive_modules'] if i]
        self.fault_after = p['unresponsive_after_s']
        for i in self.faulty:
            if not 1 <= i <= self.n:
                raise ConfigError('vsa_cube_sim unresponsive_modules', f'{i}: allowed 1..{self.n} (0 = none)')
        self.shaft_names = shaft_names(self.n)
        self.cmd_names = self.shaft_names + preset_names(self.n)
        self.state_names = module_state_names(self.n)
        self.eq = None
        self.preset = None
        self.started = False
        self.faults_applied = False
        self.steps = 0
        self.step_wall = 0.0
        self.unconverged = 0
        self.timeout_steps = 0   # lockstep: steps taken without a command (lockstep_timeout_s ran out)
        self.last_step_wall = time.monotonic()
        self.meas_pub = t.create_publisher(JointState, MODULE_MEASUREMENTS, QoS.STREAM)
        self.tip_pub = t.create_publisher(PointStamped, PEN_TIP, QoS.STREAM)
        self.wrench_pub = t.create_publisher(WrenchStamped, CONTACT_WRENCH, QoS.STREAM)
        self.contact_pub = t.create_publisher(Bool, IN_CONTACT, QoS.STREAM)
        self.clock_pub = t.create_publisher(Clock, CLOCK, QoS.CLOCK) if self.publish_clock else None
        self.robot = self._robot_state(p['urdf_file']) if p['publish_tf'] else None
        self.diag = Diagnostics(t, f'{t.node_name}: simulation')
        self.diag.set(OK, 'waiting for the first command')
        self._js = JointState(name=[], position=[], velocity=[], effort=[])
        t.create_subscription(JointTrajectory, MODULE_COMMAND, self._on_command, QoS.COMMAND)
        t.add_on_set_parameters_callback(self._on_set)
        dt = 1.0 / self.sim.params.rate_hz
        if self.mode == 'realtime':
            t.create_timer(dt / self.rtf, self._step)
        t.create_timer(max(0.01, min(0.2, self.lockstep_timeout / 2)), self._watchdog)
        t.create_timer(1.0, self._report)

    def _robot_state(self, urdf_file: str) -> RobotStatePublishers:
        """/robot_description and /tf_static sent (latched, sim time 0); /tf follows in :meth:`_publish`."""
        robot = RobotStatePublishers(self.t, load_description('', urdf_file, 'vsa_cube_sim urdf_file'),
                                     static_stamp=time_msg(0))
        moving = {j.name for j in robot.tree.moving}
        missing = [name for name in self.shaft_names if name not in moving]
        if missing:
            raise ConfigError('vsa_cube_sim urdf_file', f'{urdf_file}: no moving joint named {", ".join(missing)} '
                              f'(the URDF moves {", ".join(sorted(moving)) or "nothing"})')
        return robot

    # ---- parameters
    def _on_set(self, changes):
        """Run-time changes: fault injection and the lockstep timeout (the rest is read-only in the table)."""
        faulty = [int(i) for i in changes.get('unresponsive_modules', self.faulty) if i]
        if any(not 1 <= i <= self.n for i in faulty):
            return False, f'unresponsive_modules {faulty}: allowed 1..{self.n} (0 = none)'
        for i in range(self.n):
            self.sim.set_module_responding(i, True)
        self.faulty = faulty
        self.fault_after = changes.get('unresponsive_after_s', self.fault_after)
        self.lockstep_timeout = changes.get('lockstep_timeout_s', self.lockstep_timeout)
        self.faults_applied = False
        return True, ''

    # ---- commands
    def _on_command(self, msg: JointTrajectory) -> None:
        try:
            order = name_order(msg.joint_names, self.cmd_names, 'command')
            if len(msg.points) != 1:
                raise VsaCubebotError(f'command has {len(msg.points)} points, expected 1 (the reference to hold now)')
            pos = msg.points[0].positions
            if len(pos) != 2 * self.n:
                raise VsaCubebotError(f'command has {len(pos)} positions, expected {2 * self.n}')
            v = np.asarray(pos, dtype=float)[order]
            if not np.all(np.isfinite(v)):
                raise VsaCubebotError(f'command holds non-finite values {v.tolist()}')
            eq, preset = v[:self.n], v[self.n:]
            problem = command_violation(eq, preset, *self._limits)    # the modules' firmware limits
            if problem:
                raise VsaCubebotError(problem)
            if self.started:
                self.sim.set_references(eq, preset)
            else:
                state = self.sim.reset(eq, preset)
                self.started = True
                self.diag.set(OK, 'running')
                self._publish(state)
        except VsaCubebotError as exc:
            self.diag.reject('command', str(exc))
            return
        self.eq, self.preset = eq, preset
        if self.mode == 'lockstep' and not (self.clock_pub is not None and stamp_ns(msg.header.stamp) < self._sim_ns()):
            self._step()          # (with /clock: not for a command stamped before now, see the module docstring)

    def _sim_ns(self) -> int:
        """The sim time (ns) as :meth:`_publish` stamps it."""
        return int(round(self.sim.time * 1e9))

    # ---- stepping
    def _watchdog(self) -> None:
        if not self.started and self.clock_pub is not None:
            self.clock_pub.publish(Clock(clock=time_msg(0)))  # sim time 0 until the first command
        elif self.mode == 'lockstep' and self.started and time.monotonic() - self.last_step_wall > self.lockstep_timeout:
            self.timeout_steps += 1
            self.t.logger.warning(f'lockstep: no command for {self.lockstep_timeout:g} s (lockstep_timeout_s): stepped '
                                  f'without one ({self.timeout_steps} so far)', throttle_duration_sec=1.0)
            self._step()

    def _step(self) -> None:
        if not self.started:
            return
        if self.faulty and not self.faults_applied and self.sim.time >= self.fault_after:
            for i in self.faulty:
                self.sim.set_module_responding(i - 1, False)
            self.faults_applied = True
            self.t.logger.warning(f'fault injection: modules {self.faulty} stop answering at t = {self.sim.time:.3f} s')
        w0 = time.perf_counter()
        state = self.sim.step()
        self.step_wall += time.perf_counter() - w0
        self.steps += 1
        if not state.converged:
            self.unconverged += 1
        self.last_step_wall = time.monotonic()
        self._publish(state)

    def _publish(self, s) -> None:
        ns = int(round(s.time * 1e9))
        stamp = time_msg(ns)
        if self.clock_pub is not None:
            self.clock_pub.publish(Clock(clock=stamp))
        responding = self.sim.module_responding
        names, pos, vel, eff = self._js.name, self._js.position, self._js.velocity, self._js.effort
        names.clear(), pos.clear(), vel.clear(), eff.clear()
        for i in range(self.n):
            if not responding[i]:
                continue
            names += self.state_names[3 * i:3 * i + 3]
            pos += [float(s.theta[i, 0]), float(s.theta[i, 1]), float(s.q[i])]
            vel += [float(s.dtheta[i, 0]), float(s.dtheta[i, 1]), float(s.dq[i])]
            eff += [0.0, 0.0, float(s.shaft_torque[i])]
        self._js.header = Header(stamp=stamp, frame_id='')
        self.meas_pub.publish(self._js)
        header = Header(stamp=stamp, frame_id=FRAME_ID)
        p = s.pen_tip
        self.tip_pub.publish(PointStamped(header=header, point=Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))))
        f, m = s.contact_force, s.contact_torque
        self.wrench_pub.publish(WrenchStamped(header=header, wrench=Wrench(
            force=Vector3(x=float(f[0]), y=float(f[1]), z=float(f[2])),
            torque=Vector3(x=float(m[0]), y=float(m[1]), z=float(m[2])))))
        self.contact_pub.publish(Bool(data=bool(s.in_contact)))
        if self.robot is not None:
            self.robot.publish_tf(ns, dict(zip(self.shaft_names, s.q.tolist())))

    def _report(self) -> None:
        if not self.started:
            return
        per_step = self.step_wall / self.steps if self.steps else 0.0
        rtf = (1.0 / self.sim.params.rate_hz) / per_step if per_step > 0 else 0.0
        s = self.sim.state
        values = {'sim_time_s': self.sim.time, 'steps': self.steps, 'step_wall_ms': per_step * 1e3,
                  'core_real_time_factor': rtf, 'unconverged_steps': self.unconverged,
                  'timeout_steps': self.timeout_steps,
                  'in_contact': bool(s.in_contact), 'normal_force_n': float(s.normal_force),
                  'modules_responding': self.sim.module_responding.astype(int).tolist()}
        level, text = OK, 'running'
        if self.faults_applied:
            level, text = WARN, f'fault injection: modules {self.faulty} not answering'
        if np.any(self.sim.deflection_exceeded):
            level, text = WARN, f'spring deflection limit exceeded at joints {np.flatnonzero(self.sim.deflection_exceeded) + 1}'
        self.diag.set(level, text, values)


def main(argv: Optional[List[str]] = None) -> int:
    return run_node(VsaCubeSim, argv, 'vsa_cube_sim')


if __name__ == '__main__':
    sys.exit(main())
