"""Node ``torque_arm_sim``: a simulated torque-controlled arm (seed 001) on ROS 2 topics.

Thin wiring of :class:`~vsa_cubebot_control.sim.torque_arm.TorqueArmSim` (Pinocchio forward
dynamics with armature, viscous / Coulomb / stiction friction, torque offsets, pedestal clamp
through a 6-axis F/T sensor)::

    python -m vsa_cubebot_control.nodes.torque_arm_sim [--transport dds] \
        [--params-file config/torque_arm_sim.yaml] [--ros-args -p pedestal_clamp:=true]

Subscribes ``/<controller_name>/commands`` (std_msgs/Float64MultiArray, joint torques in Nm in
the order of parameter ``joints``; read best effort, the newest only: ``QoS.LATEST``). Publishes ``/joint_states`` (stream QoS;
position rad, velocity rad/s, effort = the applied torque command in Nm; header.stamp = wall
time of publication), ``/ft_sensor/wrench`` (WrenchStamped, the force/torque the pedestal
exerts on the tool, N and Nm in ``base_link`` axes, only while clamped) and ``/diagnostics``.

Timing: a timer at ``tick_rate_hz`` (default: ``physics_rate_hz``, >= 1000 Hz) advances the
physics by as many steps of 1/physics_rate_hz as wall time requires (at most ``max_catch_up_steps``
per tick; beyond that the simulation falls behind wall time and counts an overrun), then publishes
one joint state (the newest) if ``publish_rate_hz`` made one due during those steps. The latest
command is applied with zero-order hold. A ``tick_rate_hz`` below the physics rate (e.g. equal to
a lower ``publish_rate_hz``) integrates the same steps with the same dt, in bunches: a command then
waits up to one tick period, not one step, for the first step it acts on, and the process spends
far less CPU on its timer (tests that check the loop's wiring use it; a 1 kHz loop keeps the default).

Command safety: before the first command the joints are braked (held still, as a real drive's
brakes would; ``brake_until_first_command``). A command older than ``command_timeout`` makes
the sim apply zero torque and report it (level WARN); a real drive would engage its brakes
instead. A command with the wrong length, a NaN/inf or a torque beyond the URDF effort limit is
rejected and counted (the last good one is kept).

Latency bookkeeping (for ``bench/bench_servo_loop.py``): an effort command whose layout names
its source joint-state stamp (see :mod:`._effort_commands`) gives the command latency = arrival time -
that stamp. A **missed cycle** = a published joint state for which no command computed from it
(or from a newer state) arrived within one publication period of its stamp: the servo + two DDS
hops missed the 1-ms deadline. Separately counted: **stale steps** = publications at which the
command answering the previous state had not arrived yet (the physics ran on an older command);
these also include the sim's own timer jitter (a late tick is followed by an early one on the
1 ms grid, leaving the servo no time), counted as **late ticks** (> 1.5 tick periods after the last).
Summaries go to /diagnostics; ``latency_file`` (if set) receives the counters, all latency
samples with the state stamps they answer and the stamps of the counted and of the missed states
(ns) as an ``.npz`` archive at shutdown (:meth:`TorqueArmSimNode.latency_record`).
"""

import collections
import math
import os
import sys
import time
from typing import Any, List, Mapping, Optional

import numpy as np

from ..errors import InputError
from ..output_files import atomic_output
from ..parameter_table import Param, ParameterTable
from ..arm_setup import load_arm
from ..servo.friction import FrictionModel
from ..sim.torque_arm import TorqueArmSim
from ..transport import QoS, SetParametersResult, Transport, run_node
from ..transport.parameter_table import declare_table
from ..transport.messages import (DiagnosticArray, Float64MultiArray, Header, JointState, Vector3, Wrench,
                                  WrenchStamped)
from ._diagnostics import OK, WARN, single_status_array
from ._effort_commands import command_source_stamp_ns
from ._realtime import freeze_startup_objects
from ._stamps import time_msg
from ..topics import DIAGNOSTICS, FT_WRENCH, JOINT_STATES

NODE_NAME = 'torque_arm_sim'
LATENCY_CAPACITY = 200_000
#: latency samples behind the /diagnostics percentiles: the last ~2 s at 1 kHz. Over all samples
#: the 2 Hz diagnostics took 0.4 ms after 20 s and 5 ms after 200 s, holding up the loop
DIAGNOSTICS_WINDOW = 2000


#: A command's source-stamp label further ahead of this clock (ns) is ignored for the latency and
#: missed-cycle statistics: a foreign or wrong clock would mark every pending state answered.
MAX_LABEL_AHEAD_NS = 1_000_000_000

#: Friction parameters, declared only for an arm whose plant friction is viscous + Coulomb + stiction.
FRICTION_PARAMETERS = ('friction_viscous', 'friction_coulomb', 'friction_stiction')
#: The node's parameters, the one source (msg_docs/parameters/torque_arm_sim.md).
PARAMETERS = ParameterTable(NODE_NAME, (
    Param('arm', 'k1607', "arm model: 'k1607', 'panda' or a section of arm_config", read_only=True),
    Param('arm_config', '', "arm set-up file in the layout of config/nist_servo.yaml ('' = the installed one)",
          read_only=True),
    Param('armature', True, "include the drives' reflected inertia (needed for the paper's joint gains)",
          read_only=True),
    Param('joints', None, 'joint names (command order)', type='string_array', read_only=True,
          default_from='the URDF joint names'),
    Param('controller_name', 'effort_controller', 'commands come from /<controller_name>/commands', read_only=True),
    Param('base_frame', 'base_link', 'frame_id of /ft_sensor/wrench', read_only=True),
    Param('physics_rate_hz', 1000.0, 'physics rate (the sim steps at 1 kHz or faster)', 'Hz',
          range=(1000.0, 20000.0), read_only=True),
    Param('publish_rate_hz', None, 'joint-state rate, at most physics_rate_hz', 'Hz', range=(0.0, 20000.0),
          type='double', exclusive_min=True, read_only=True, default_from='physics_rate_hz'),
    Param('tick_rate_hz', None, 'timer rate: each tick steps the physics as far as wall time requires; below '
          'physics_rate_hz a command waits up to one tick period for its first step', 'Hz', range=(0.0, 20000.0),
          type='double', exclusive_min=True, read_only=True, default_from='physics_rate_hz'),
    Param('max_catch_up_steps', 20, 'most physics steps per timer tick', range=(1, 1_000_000), read_only=True),
    Param('command_timeout', 0.1, 'no command for this long -> zero torque + diagnostic', 's', range=(0.0, math.inf),
          exclusive_min=True),
    Param('brake_until_first_command', True, 'hold the joints still until the first command arrives',
          read_only=True),
    Param('initial_configuration', 'figure3', 'named start configuration of the arm set-up (config/nist_servo.yaml '
          'configurations)', read_only=True),
    Param('initial_positions', [0.0], 'start joint positions; overrides initial_configuration when it has one '
          'value per joint', 'rad', type='double_array', read_only=True),
    Param('friction', True, 'simulate joint friction', read_only=True),
    Param('friction_viscous', None, 'viscous friction per joint', 'Nm s/rad', type='double_array', read_only=True,
          default_from="the arm set-up's plant friction"),
    Param('friction_coulomb', None, 'Coulomb friction per joint', 'Nm', type='double_array', read_only=True,
          default_from="the arm set-up's plant friction"),
    Param('friction_stiction', None, 'stiction breakaway per joint (paper: ~22 joint 1 .. ~2 joint 7)', 'Nm',
          type='double_array', read_only=True, default_from="the arm set-up's plant friction (0 without stiction)"),
    Param('torque_offset', None, 'constant torque added to every command, one per joint', 'Nm',
          type='double_array', default_from='0.0 for every joint'),
    Param('clamp_stiffness', [3e6, 3e6, 3e6, 3e5, 3e5, 3e5], 'pedestal clamp stiffness', 'N/m x3, Nm/rad x3',
          read_only=True),
    Param('pedestal_clamp', False, 'bolt the tool to the pedestal at its current pose'),
    Param('latency_file', '', 'write the latency counters and samples (ns, .npz) here at shutdown', read_only=True),
    Param('latency_skip_s', 1.0, 'latency / missed-cycle bookkeeping starts this long after the first command '
          '(warm-up)', 's', range=(0.0, math.inf), read_only=True),
    Param('diagnostics_rate_hz', 2.0, 'diagnostics rate', 'Hz', range=(0.0, 1000.0), exclusive_min=True,
          read_only=True),
))


class TorqueArmSimNode:
    """Physics on a wall-clock timer, ZOH commands, joint states / F/T out; see the module docstring."""

    def __init__(self, transport: Transport) -> None:
        self.t = transport
        # first what the other defaults come from: the arm set-up and the physics rate
        head = declare_table(transport, [PARAMETERS[name] for name in ('arm', 'arm_config', 'armature',
                                                                       'physics_rate_hz')])
        setup = load_arm(head['arm'], path=head['arm_config'] or None, armature=head['armature'])
        robot = setup.robot
        self.n = n = robot.nv
        self._effort_limit = np.where(robot.effort_limit > 0, robot.effort_limit, np.inf)   # Nm; commands beyond: rejected
        plant = setup.friction
        own_friction = isinstance(plant, FrictionModel)
        rate = head['physics_rate_hz']
        defaults = {'joints': list(robot.joint_names), 'publish_rate_hz': rate, 'tick_rate_hz': rate,
                    'torque_offset': [0.0] * n}
        if own_friction:
            defaults.update(friction_viscous=[float(v) for v in plant.viscous],
                            friction_coulomb=[float(v) for v in plant.coulomb],
                            friction_stiction=[float(v) for v in (plant.stiction if plant.stiction is not None
                                                                  else np.zeros(n))])
        p = declare_table(transport, [q for q in PARAMETERS if q.name not in head
                                      and (own_friction or q.name not in FRICTION_PARAMETERS)], defaults)
        joints = p['joints']
        if len(joints) != n or len(set(joints)) != n:
            raise InputError('joints', joints, f'{n} distinct joint names')
        self.joints = list(joints)
        controller = p['controller_name']
        self.base_frame = p['base_frame']
        pub_rate = p['publish_rate_hz']
        if not pub_rate <= rate:
            raise InputError('publish_rate_hz', pub_rate, f'(0, {rate}] Hz (at most physics_rate_hz)')
        self.max_catch_up = p['max_catch_up_steps']
        tick_rate = p['tick_rate_hz']
        if not tick_rate <= rate:
            raise InputError('tick_rate_hz', tick_rate, f'(0, {rate}] Hz (at most physics_rate_hz)')
        if rate / tick_rate > self.max_catch_up + 1e-9:
            raise InputError('tick_rate_hz', tick_rate, f'>= physics_rate_hz / max_catch_up_steps = '
                             f'{rate / self.max_catch_up:g} Hz (else every tick falls behind wall time)')
        self.command_timeout = p['command_timeout']
        self.brake_until_first_command = p['brake_until_first_command']
        config = p['initial_configuration']
        q0 = p['initial_positions']
        if len(q0) == n:
            q_init = np.array(q0, dtype=float)
        elif config in setup.configurations:
            q_init = setup.configurations[config]
        else:
            raise InputError('initial_configuration', config, 'one of ' + ', '.join(setup.configurations))
        friction = p['friction']
        if own_friction:
            plant = FrictionModel.create(n, p['friction_viscous'], p['friction_coulomb'], p['friction_stiction'])
        offset = p['torque_offset']
        self.clamp_stiffness = list(p['clamp_stiffness'])
        clamp = p['pedestal_clamp']
        self.latency_file = p['latency_file']
        self.latency_skip = p['latency_skip_s']
        diag_rate = p['diagnostics_rate_hz']

        self.sim = TorqueArmSim(robot, 1.0 / rate, q0=q_init, friction=plant if friction else None,
                                torque_offset=self._vector('torque_offset', offset))
        if clamp:
            self.sim.clamp_tool(self.clamp_stiffness)
        transport.add_on_set_parameters_callback(self._on_set_parameters)

        self.dt = self.sim.dt
        self.tick = 1.0 / tick_rate          # s, the timer's period (>= dt)
        self.publish_every = max(1, int(round(rate / pub_rate)))
        self._deadline_ns = int(round(self.publish_every * self.dt * 1e9))
        self.tau = np.zeros(n)
        self._zero = np.zeros(n)
        self._have_command = False
        self._first_command_mono: Optional[float] = None
        self._command_mono = -math.inf
        self._stale = False
        self._start_mono: Optional[float] = None
        self.steps = 0
        self.overruns = 0
        self.commands = 0
        self.rejected = 0
        self.published = 0
        self.missed = 0            # states not answered within one publication period (deadline)
        self.checked = 0
        self.stale_steps = 0       # publications while the previous state was still unanswered
        self.stale_checked = 0
        self.late_ticks = 0        # stepping ticks more than 1.5 tick periods after the previous one
        self.ticks = 0
        self._pending: collections.deque = collections.deque()   # counted stamps not yet answered
        self._last_tick_mono: Optional[float] = None
        self._first_counted_ns = 0
        self._last_problem = ''
        self._latency = np.zeros(LATENCY_CAPACITY, dtype=np.int64)
        self._latency_source = np.zeros(LATENCY_CAPACITY, dtype=np.int64)   # the state stamp each sample answers (ns)
        self._missed_stamps = np.zeros(LATENCY_CAPACITY, dtype=np.int64)   # stamps of missed states (ns)
        self._published_stamps = np.zeros(LATENCY_CAPACITY, dtype=np.int64)   # stamps of counted states (ns)
        self._n_latency = 0
        self._n_counted = 0
        self._last_published_ns = 0
        self._answered_ns = 0
        self._msg = JointState(name=list(self.joints), position=[0.0] * n, velocity=[0.0] * n, effort=[0.0] * n)

        self.state_pub = transport.create_publisher(JointState, JOINT_STATES, QoS.STREAM)
        self.ft_pub = transport.create_publisher(WrenchStamped, FT_WRENCH, QoS.STREAM)
        self.diag_pub = transport.create_publisher(DiagnosticArray, DIAGNOSTICS, QoS.STREAM)
        transport.create_subscription(Float64MultiArray, f'/{controller}/commands', self._on_command, QoS.LATEST)
        transport.create_timer(self.tick, self._on_timer)
        self._diagnostics_due = False
        transport.create_timer(1.0 / diag_rate, self._on_diagnostics_timer)
        # numpy's first percentile call imports and sets up ~6 ms worth of code: do it now, not in the
        # first diagnostics with latency samples (which missed one cycle of every benchmark run)
        np.percentile(np.zeros(2), [50, 99, 100])
        # the first diagnostics (building and writing a DiagnosticArray for the first time) cost ~1-5 ms
        # more than the later ones: publish it now, at start-up, not in the 1 kHz loop
        self.publish_diagnostics()
        freeze_startup_objects()    # no multi-ms full GC pauses in the 1 kHz loop

    # ------------------------------------------------------------ parameters
    def _vector(self, name: str, values: Any) -> np.ndarray:
        arr = np.asarray(values, dtype=float)
        if arr.shape != (self.n,) or not np.all(np.isfinite(arr)):
            raise InputError(name, values, f'{self.n} finite values')
        return arr

    def _on_set_parameters(self, changes: Mapping[str, Any]) -> SetParametersResult:
        try:
            offset = self._vector('torque_offset', changes['torque_offset']) if 'torque_offset' in changes else None
            timeout = changes.get('command_timeout', self.command_timeout)   # in range: declare_table's guard
        except InputError as exc:
            return SetParametersResult(False, str(exc))
        if offset is not None:
            self.sim.torque_offset = offset
        self.command_timeout = timeout
        if 'pedestal_clamp' in changes:
            if changes['pedestal_clamp'] and self.sim.clamp is None:
                self.sim.clamp_tool(self.clamp_stiffness)
            elif not changes['pedestal_clamp']:
                self.sim.release()
        return SetParametersResult(True)

    # ------------------------------------------------------------ inputs
    def _on_command(self, msg: Float64MultiArray) -> None:
        now_ns = time.time_ns()
        data = np.asarray(msg.data, dtype=float)
        if data.shape != (self.n,) or not (np.abs(data) <= self._effort_limit).all():   # False for NaN
            self.rejected += 1
            self._last_problem = (f'rejected command: {self.n} finite torques within the URDF effort limits '
                                  f'expected, got {list(msg.data)!r}')[:200]
            self.t.logger.warning(self._last_problem, throttle_duration_sec=1.0)
            return
        self.tau[:] = data
        self._have_command = True
        self._command_mono = time.monotonic()
        self.commands += 1
        if self._first_command_mono is None:
            self._first_command_mono = self._command_mono
        source = command_source_stamp_ns(msg.layout.dim)
        if source and source <= now_ns + MAX_LABEL_AHEAD_NS and self._counting():   # a future label is not a measurement
            self._answered_ns = max(self._answered_ns, source)
            if self._n_latency < LATENCY_CAPACITY:
                self._latency[self._n_latency] = now_ns - source
                self._latency_source[self._n_latency] = source
                self._n_latency += 1
            pending = self._pending
            while pending and pending[0] <= source:     # this command answers these states (or newer)
                stamp = pending.popleft()
                self.checked += 1
                if now_ns - stamp > self._deadline_ns:
                    self._miss(stamp)
        if self._diagnostics_due:
            self.publish_diagnostics()

    def _on_diagnostics_timer(self) -> None:
        # while commands flow, publish right after the next one arrives (the slack before the next
        # tick), never between a joint state and the command that answers it
        if self._have_command and not self._stale:
            self._diagnostics_due = True
        else:
            self.publish_diagnostics()

    # ------------------------------------------------------------ physics
    def _on_timer(self) -> None:
        now = time.monotonic()
        if self._start_mono is None:
            self._start_mono = now - self.tick              # the first tick takes the first tick's step(s)
        due = int((now - self._start_mono) / self.dt + 1e-6) - self.steps    # 1e-6: float round-off
        if due <= 0:
            if self._last_tick_mono is None or now - self._last_tick_mono < 0.5 * self.tick:
                return
            # the timer woke earlier in its period than at the anchor (the first tick's wake-up
            # latency was larger): re-anchor on this tick instead of skipping it, which used to
            # hold back one state by a whole period and bunch the next two (up to ~15 % of ticks)
            self._start_mono = now - (self.steps + 1) * self.dt
            due = 1
        if self._counting() and self._last_tick_mono is not None:
            self.ticks += 1
            self.late_ticks += now - self._last_tick_mono > 1.5 * self.tick   # the next one comes early
        self._last_tick_mono = now
        if due > self.max_catch_up:
            self.overruns += 1
            self._start_mono += (due - self.max_catch_up) * self.dt    # fall behind wall time
            due = self.max_catch_up
        stale = self._have_command and now - self._command_mono > self.command_timeout
        if stale != self._stale:
            self._stale = stale
            if stale:
                self._last_problem = f'no command for {self.command_timeout} s: applying zero torque'
                self.t.logger.warning(self._last_problem)
            self.publish_diagnostics()
        tau = self._zero if stale else self.tau
        sim = self.sim
        publish = False
        for _ in range(due):
            if self._have_command or not self.brake_until_first_command:
                sim.step(tau)
            else:
                sim.t += sim.dt                     # braked: joints held
            self.steps += 1
            publish |= self.steps % self.publish_every == 0
        if publish:                                 # after a catch-up only the newest state matters
            self._publish_state(tau)

    def _miss(self, stamp_ns: int) -> None:
        if self.missed < LATENCY_CAPACITY:
            self._missed_stamps[self.missed] = stamp_ns
        self.missed += 1

    def _counting(self) -> bool:
        first = self._first_command_mono
        return first is not None and time.monotonic() - first >= self.latency_skip

    def _publish_state(self, tau: np.ndarray) -> None:
        ns = time.time_ns()
        counting = self._counting()
        if self._last_published_ns and counting:
            self.stale_checked += 1
            self.stale_steps += self._answered_ns < self._last_published_ns
        pending = self._pending
        while pending and ns - pending[0] > self._deadline_ns:    # deadline passed, still unanswered
            self.checked += 1
            self._miss(pending.popleft())
        msg = self._msg
        msg.header = Header(stamp=time_msg(ns))
        msg.position = self.sim.q.tolist()
        msg.velocity = self.sim.qdot.tolist()
        msg.effort = tau.tolist()
        self.state_pub.publish(msg)
        self._last_published_ns = ns
        if counting:
            pending.append(ns)
            if self._n_counted < LATENCY_CAPACITY:
                self._published_stamps[self._n_counted] = ns
                self._n_counted += 1
            if not self._first_counted_ns:
                self._first_counted_ns = ns
        self.published += 1
        if self.sim.clamp is not None:
            w = self.sim.wrench
            self.ft_pub.publish(WrenchStamped(header=Header(stamp=msg.header.stamp, frame_id=self.base_frame),
                                              wrench=Wrench(force=Vector3(x=float(w[0]), y=float(w[1]), z=float(w[2])),
                                                            torque=Vector3(x=float(w[3]), y=float(w[4]),
                                                                           z=float(w[5])))))

    # ------------------------------------------------------------ reporting
    def latency_summary(self, last: Optional[int] = None) -> dict:
        """Command latency (ms) p50 / p99 / max over all samples (or the ``last`` ones) and the
        missed cycles (%) so far."""
        lat = self._latency[max(0, self._n_latency - last) if last else 0:self._n_latency] * 1e-6
        out = {'samples': int(lat.size), 'missed_cycles': self.missed, 'checked_cycles': self.checked,
               'missed_percent': 100.0 * self.missed / self.checked if self.checked else float('nan'),
               'stale_steps': self.stale_steps, 'stale_checked': self.stale_checked,
               'late_ticks': self.late_ticks, 'ticks': self.ticks}
        for key, pct in (('p50_ms', 50), ('p99_ms', 99), ('max_ms', 100)):
            out[key] = float(np.percentile(lat, pct)) if lat.size else float('nan')
        return out

    def publish_diagnostics(self) -> None:
        """Sim status: braked / running / zero torque (stale command), counters, latency summary."""
        self._diagnostics_due = False
        if not self._have_command:
            level, message = (OK, 'braked, waiting for the first command') if self.brake_until_first_command \
                else (WARN, 'no command yet: zero torque')
        elif self._stale:
            level, message = WARN, f'stale command (> {self.command_timeout} s): zero torque (a real drive would brake)'
        else:
            level, message = OK, 'running'
        s = self.latency_summary(last=DIAGNOSTICS_WINDOW)
        values = [('sim_time', f'{self.sim.t:.3f}'), ('steps', self.steps), ('overruns', self.overruns),
                  ('commands', self.commands), ('rejected_commands', self.rejected), ('published', self.published),
                  ('stale_command', self._stale), ('pedestal_clamp', self.sim.clamp is not None),
                  ('latency_p50_ms', f"{s['p50_ms']:.3f}"), ('latency_p99_ms', f"{s['p99_ms']:.3f}"),
                  ('latency_max_ms', f"{s['max_ms']:.3f}"), ('missed_cycles', self.missed),
                  ('checked_cycles', self.checked), ('stale_steps', self.stale_steps),
                  ('late_ticks', self.late_ticks), ('malformed_samples', self.t.malformed_samples),
                  ('last_problem', self._last_problem)]
        self.diag_pub.publish(single_status_array(self.t.now_msg(), self.t.fully_qualified_name.lstrip('/'),
                                               level, message, values, hardware_id=self.sim.robot.name))

    def latency_record(self) -> dict:
        """The counters and samples that :meth:`close` writes (arrays of ns): ``latency_ns`` with the
        state stamp each sample answers (``latency_source_ns``), the stamps of the counted states
        (``published_ns``) and of the missed ones (``missed_stamps_ns``); each array keeps its first
        LATENCY_CAPACITY entries."""
        return dict(latency_ns=self._latency[:self._n_latency].copy(),
                    latency_source_ns=self._latency_source[:self._n_latency].copy(),
                    published_ns=self._published_stamps[:self._n_counted].copy(), missed=self.missed,
                    missed_stamps_ns=self._missed_stamps[:min(self.missed, LATENCY_CAPACITY)].copy(),
                    checked=self.checked, overruns=self.overruns, stale_steps=self.stale_steps,
                    stale_checked=self.stale_checked, late_ticks=self.late_ticks, ticks=self.ticks,
                    deadline_ns=self._deadline_ns, first_counted_ns=self._first_counted_ns,
                    capacity=LATENCY_CAPACITY)

    def close(self) -> None:
        """Write :meth:`latency_record` to ``latency_file`` (.npz) atomically, if asked."""
        if not self.latency_file:
            return
        record = self.latency_record()

        def write(tmp: str) -> None:
            with open(tmp, 'wb') as fh:
                np.savez(fh, **record)
        atomic_output(os.path.abspath(self.latency_file), write)


def main(argv: Optional[List[str]] = None) -> int:
    return run_node(TorqueArmSimNode, argv, NODE_NAME)


if __name__ == '__main__':
    sys.exit(main())
