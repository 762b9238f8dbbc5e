"""``module_bridge``: plays the equilibrium + preset plan out in time and drives the modules.

Input: ``/circle/preset_trajectory`` (plan QoS; 4 ``cube<i>_shaft_joint`` (rad) then 4
``cube<i>_stiffness_preset_virtual_joint`` (rad)). At ``rate_hz`` (default 200 Hz, node clock:
wall time, or ``/clock`` with ``use_sim_time``) it interpolates the plan linearly at the time since
the start of playing (repeating the circle when ``repeat``) and commands the modules:

- ``modules: sim`` (:class:`._module_drivers.SimModules`): publishes ``/vsa_cubes/command``
  (JointTrajectory, one point, command QoS) for ``vsa_cube_sim`` and reads ``/vsa_cube_sim/measurements``;
- ``modules: serial`` (:class:`._module_drivers.SerialModules`): the RS-485 bus
  (:class:`..vsa.bus.ModuleBus` on ``port``): one SET_POS_STIFF per module per tick, GET_MEASUREMENTS
  round-robin (one module per tick).

The playback itself is :class:`..vsa.plan_player.PlanPlayer` (pure); the parameters are the
``PARAMETERS`` table.

Output: ``/joint_states`` (qb names ``cube<i>_motor_1_joint``, ``cube<i>_motor_2_joint``,
``cube<i>_shaft_joint``; positions rad, velocities rad/s, effort Nm shaft-only) and
``/diagnostics``: ``module_bridge: playback`` plus one ``module_bridge: cube<i>`` per module
(OK, or ERROR when it stops answering: no measurement for ``module_timeout_s`` / a bus error).

Stiffness: the plan's presets (the optimiser's), or, with ``fixed_stiffness_nm_per_rad`` > 0, one
stiffness for every joint turned into presets by the datasheet lookup (the paper's trials I and II).

Gravity compensation (on by default, ``gravity_compensation``): the bridge knows the preset it
commands, so it is the node that shifts each equilibrium by the springs' sag under the arm's
weight at that preset (:func:`..vsa.gravity_compensation.gravity_compensated_equilibrium`,
``g(q)`` from :mod:`..arm.gravity` with the ``arm.links.*`` of the arm config). Computed once per plan
(vectorised over the points), never in the tick.

Faults: a malformed plan (names, lengths, NaN, times), any command of it outside the module limits
(:func:`..vsa.command_check.command_violation`: presets within 0..preset limit, both motors within
the position limit, after override and gravity compensation; in sim and serial mode alike), or a
fixed stiffness outside the usable range are rejected with an ERROR diagnostic and never sent; the
last good plan keeps playing. When the plan's publisher goes away (``preset_lookup`` stopped) the
bridge stops advancing and keeps commanding the last reference it sent (HOLD, WARN diagnostic)
until a plan publisher is back. Every reference is range-checked again before it is sent and,
if outside, never sent (the last safe one is repeated, ``rejected_commands``). Numeric parameters
are range-checked (the ranges of :data:`PARAMETERS`) at start-up and on every change. The serial path clamps references to the firmware position limit
(WARN). Nothing allocates in the tick beyond the outgoing message.

Lifecycle (a managed node, :mod:`..transport.lifecycle_services`; ``ros2 lifecycle set
/module_bridge deactivate`` works on both transports): unconfigured / finalized -> no command to
the modules; inactive -> the playback stands still and the last reference sent is repeated
(nothing is sent if none was ever sent); ``activate`` -> the playback resumes from where it stood
(phase 0 the first time), so the reference continues without a jump. ``autostart`` (default true:
the demo and the launch files behave as before) configures and activates at start.
"""

import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np

from ..arm.gravity import gravity_torque
from ..config_files import load_parameters, share_file
from ..design_setup import load_chain, load_links
from ..errors import ConfigError, VsaCubebotError
from ..sim.world import CONFIG_FILE, NODE_NAME, world_config_from_parameters
from ..transport import QoS, Transport, run_node
from ..transport.lifecycle import ACTIVE, INACTIVE
from ..transport.lifecycle_services import LifecycleInterface
from ..transport.messages import JointState, JointTrajectory
from ..transport.parameter_table import Param, declare_table
from ..vsa.gravity_compensation import gravity_compensated_equilibrium
from ..vsa.command_check import command_violation
from ..vsa.module_config import load_vsa_config
from ..vsa.plan_player import PlanPlayer
from ._diagnostics import ERROR, OK, WARN, Diagnostics, diagnostic_status
from ._module_drivers import ModuleDriver, SerialModules, SimModules
from ._joint_names import module_state_names, preset_names, shaft_names
from ._trajectory_msgs import joint_state_msg, parse_trajectory
from ..topics import JOINT_STATES, PRESET_TRAJECTORY

#: The bridge's parameters (the one source: declared from here; config/circle_drawing.yaml agrees, tested).
PARAMETERS = (
    Param('rate_hz', 200.0, 'command rate', 'Hz', range=(1.0, 10000.0), read_only=True),
    Param('modules', 'sim', 'sim (vsa_cube_sim over topics) or serial (RS-485 bus)', read_only=True),
    Param('port', '', 'serial: the bus device, e.g. /dev/ttyUSB0 or a pty', read_only=True),
    Param('baudrate', 2_000_000, 'serial: bus speed', 'bit/s', range=(1, 100_000_000), read_only=True),
    Param('bus_timeout_s', 0.02, 'serial: wait for one reply', 's', range=(1e-4, 10.0), read_only=True),
    Param('bus_failures_for_error', 3, 'serial: consecutive failed replies before a module is ERROR',
          range=(1, 1000)),
    Param('repeat', True, 'repeat the circle'),
    Param('fixed_stiffness_nm_per_rad', 0.0, '0: the plan\'s presets; > 0: this stiffness on every joint '
          '(within the modules\' usable range)', 'Nm/rad'),
    Param('gravity_compensation', True, 'shift the equilibria by the gravity sag at the commanded preset'),
    Param('module_timeout_s', 0.5, 'no measurement for this long (node clock) -> module ERROR', 's',
          range=(1e-3, 3600.0)),
    Param('diagnostics_period_s', 0.5, 'diagnostics period', 's', range=(1e-2, 3600.0), read_only=True),
    Param('vsa_config', '', "module configuration ('' = installed config/vsa_cube.yaml)", read_only=True),
    Param('arm_config', '', "arm chain and link masses ('' = installed config/vsa_cubebot_arm.yaml)", read_only=True),
    Param('world_config', '', "gravity vector in the arm's base frame ('' = installed config/vsa_cube_sim.yaml)",
          read_only=True),
    Param('autostart', True, 'configure and activate at start; false: send nothing until ros2 lifecycle set '
          '/module_bridge configure, activate', read_only=True),
)


class ModuleBridge:
    def __init__(self, transport: Transport) -> None:
        tr = self.transport = transport
        p = declare_table(tr, PARAMETERS)
        self.rate_hz = p['rate_hz']
        if not self.rate_hz > 0:
            raise ConfigError('module_bridge rate_hz', f'{self.rate_hz!r}: must be > 0 Hz')
        self.mode = p['modules']
        if self.mode not in ('sim', 'serial'):
            raise ConfigError('module_bridge modules', f'{self.mode!r}: allowed sim or serial')
        self.port = p['port']
        self.baudrate = p['baudrate']
        self.bus_timeout = p['bus_timeout_s']
        self.repeat = p['repeat']
        self.fixed = p['fixed_stiffness_nm_per_rad']
        self.gravity_on = p['gravity_compensation']
        self.module_timeout = p['module_timeout_s']
        self.diag_period = p['diagnostics_period_s']
        vsa_cfg = load_vsa_config(p['vsa_config'] or None)
        self.arm_config = p['arm_config']
        self.world_config = p['world_config']
        self.specs = vsa_cfg.joint_modules()
        self.n = len(self.specs)
        self.plan_names = shaft_names(self.n) + preset_names(self.n)
        self.state_names = module_state_names(self.n)
        self._index = {name: k for k, name in enumerate(self.state_names)}
        self._check_fixed(self.fixed)
        self._gravity = None  # (chain, links, params list), loaded on first use
        self.diag = Diagnostics(tr, f'{tr.node_name}: playback', period_s=None)
        self.diag.set(OK, 'waiting for a preset trajectory')

        # plan (raw, as received) and the playable arrays (after override + compensation)
        self.plan_t: Optional[np.ndarray] = None
        self.plan_q: Optional[np.ndarray] = None
        self.plan_p: Optional[np.ndarray] = None
        self.eq: Optional[np.ndarray] = None       # (N, n) commanded equilibria
        self.preset: Optional[np.ndarray] = None   # (N, n) commanded presets
        self.player: Optional[PlanPlayer] = None   # plays [eq, preset] out in time
        self.period = 0.0
        self.play_start = 0.0                      # node-clock s at phase 0
        self.holding = False
        self.hold_reason = ''
        self.held_phase = 0.0
        self.paused = True                         # not active (lifecycle): the playback stands at held_phase
        self.plans = 0
        self.ticks = 0
        self._tick_wall: List[float] = []
        self._ref = np.zeros(2 * self.n)           # last reference sent: [eq..., preset...]
        self._safe_ref = np.zeros(2 * self.n)      # last reference that passed the range check
        self._sent_any = False
        # module states
        self.pos = np.zeros(3 * self.n)
        self.vel = np.zeros(3 * self.n)
        self.eff = np.zeros(3 * self.n)
        self.last_seen = np.full(self.n, -np.inf)  # node-clock s of the last measurement per module
        self.module_error = [''] * self.n
        self.bad_measurements = [0] * self.n       # non-finite measurements rejected per module
        self.last_bad = np.full(self.n, -np.inf)   # node-clock s of the last rejected measurement
        self.fail_count = [0] * self.n             # consecutive bus failures per module (serial)
        self.fail_limit = p['bus_failures_for_error']
        self._position_limits = np.array([s.position_limit for s in self.specs])
        self._preset_limits = np.array([s.preset_limit for s in self.specs])
        self.rejected_commands = 0                 # interpolated references outside the module limits
        # a measured motor or shaft beyond the motor position limit plus one spring deflection is non-physical
        self._measurement_range = self._position_limits + np.array([s.max_deflection for s in self.specs])
        self.started_at = tr.now()

        self.state_pub = tr.create_publisher(JointState, JOINT_STATES, QoS.STREAM)
        self.driver: ModuleDriver
        if self.mode == 'sim':
            self.driver = SimModules(self, bool(getattr(tr, 'use_sim_time', False)
                                                or self._param_or('use_sim_time', False)))
        else:
            self.driver = SerialModules(self, self.port, self.baudrate, self.bus_timeout)
        self.plan_sub = tr.create_subscription(JointTrajectory, PRESET_TRAJECTORY, self._on_plan, QoS.PLAN)
        tr.add_on_set_parameters_callback(self._on_set)
        self._diag_every = max(1, int(round(self.diag_period * self.rate_hz)))
        tr.create_timer(1.0 / self.rate_hz, self._tick)
        tr.create_timer(1.0, self._slow_check)
        self.lifecycle = LifecycleInterface(tr, {'activate': self._on_activate, 'deactivate': self._on_deactivate},
                                            on_state=lambda _state: self._publish_diagnostics(self.transport.now()))
        if p['autostart']:
            self.lifecycle.trigger('configure')
            self.lifecycle.trigger('activate')

    # ------------------------------------------------------------------ lifecycle
    def _on_activate(self, _previous: int) -> bool:
        """Play again from the phase the playback stood at (0 before the first activation)."""
        self.play_start = self.transport.now() - self.held_phase
        self.paused = False
        return True

    def _on_deactivate(self, _previous: int) -> bool:
        """Stop the playback where it is; the tick keeps repeating the last reference sent."""
        self.held_phase = self._phase(self.transport.now())
        self.paused = True
        return True

    # ------------------------------------------------------------------ configuration
    def _param_or(self, name: str, default: Any) -> Any:
        try:
            return self.transport.get_parameter(name)
        except VsaCubebotError:
            return default

    def _on_clock(self, msg) -> None:
        # the simulator's clock stands at 0 until it has our first reference (then it steps): repeat that
        # reference on each idle /clock until then; once the clock moved, the timer's references follow it
        if (self.eq is not None and msg.clock.sec == 0 and msg.clock.nanosec == 0
                and not np.any(np.isfinite(self.last_seen)) and self.lifecycle.state == ACTIVE):
            self._send()

    def _check_fixed(self, value: float) -> None:
        if value == 0.0:
            return
        lo = max(s.usable_min for s in self.specs)
        hi = min(s.usable_max for s in self.specs)
        if not (np.isfinite(value) and lo - 1e-9 <= value <= hi + 1e-9):
            raise ConfigError('module_bridge fixed_stiffness_nm_per_rad',
                              f'{value!r}: allowed 0 (use the plan) or {lo:g}..{hi:g} Nm/rad (usable range)')

    def _on_set(self, changes: Dict[str, Any]):
        fixed = changes.get('fixed_stiffness_nm_per_rad', self.fixed)
        gravity = changes.get('gravity_compensation', self.gravity_on)
        try:  # (read-only parameters never get here: the transport rejects them, see PARAMETERS)
            self._check_fixed(fixed)
            if self.plan_t is not None:
                eq, preset = self._playable(self.plan_q, self.plan_p, fixed, gravity)
        except VsaCubebotError as exc:
            return False, str(exc)
        self.fixed, self.gravity_on = fixed, gravity
        self.repeat = changes.get('repeat', self.repeat)
        self.module_timeout = changes.get('module_timeout_s', self.module_timeout)
        self.fail_limit = changes.get('bus_failures_for_error', self.fail_limit)
        if self.plan_t is not None:
            self._play(eq, preset)
        return True, ''

    def _load_gravity(self):
        """Chain and link inertia of the arm (``arm_config``, real or simulated alike) and the gravity
        vector in its base frame (``world_config``: how the arm stands in the world)."""
        if self._gravity is None:
            path = self.world_config or str(share_file(CONFIG_FILE))
            world = world_config_from_parameters(load_parameters(path, NODE_NAME), path, Path(path).parent)
            arm = self.arm_config or None
            self._gravity = (load_chain(arm), load_links(arm), world.sim.gravity, [s.params for s in self.specs])
        return self._gravity

    def _playable(self, q: np.ndarray, preset: np.ndarray, fixed: float, gravity: bool):
        """Equilibria and presets to command for the plan (N, n) each: override, limits, compensation."""
        if fixed > 0:
            preset = np.empty_like(q)
            for j, spec in enumerate(self.specs):
                preset[:, j] = spec.lookup.preset(np.full(q.shape[0], fixed)).preset
        eq = q
        if gravity:
            chain, links, g, params = self._load_gravity()
            eq = gravity_compensated_equilibrium(params, q, preset, gravity_torque(chain, links, q, g))
            if not np.all(np.isfinite(eq)):
                raise VsaCubebotError('gravity compensation gave non-finite equilibria')
        problem = command_violation(eq, preset, self._position_limits, self._preset_limits)
        if problem:   # every command of the plan, as it would be sent (after override and compensation)
            raise VsaCubebotError(problem)
        return np.ascontiguousarray(eq, dtype=float), np.ascontiguousarray(np.clip(preset, 0.0, None), dtype=float)

    # ------------------------------------------------------------------ inputs
    def _on_plan(self, msg: JointTrajectory) -> None:
        try:
            t, values = parse_trajectory(msg, self.plan_names, 'preset trajectory')
            q, p = values[:, :self.n], values[:, self.n:]
            if t[0] != 0.0:
                t = t - t[0]
            eq, preset = self._playable(q, p, self.fixed, self.gravity_on)
        except VsaCubebotError as exc:
            self.diag.reject('preset trajectory', str(exc))
            return
        first = self.plan_t is None
        phase = self._phase(self.transport.now()) if not first else 0.0
        self.plan_t, self.plan_q, self.plan_p = t, q, p
        self._play(eq, preset)
        period = self.period = self.player.period  # the plan holds one period, end point excluded
        self.plans += 1
        now = self.transport.now()
        if first or self.holding:
            phase = self.held_phase if self.holding else 0.0
        self.play_start = now - (phase % period if self.repeat else min(phase, period))
        self.holding = False
        self.transport.logger.info(f'plan {self.plans}: {len(t)} points, period {period:g} s, '
                           f'{"fixed stiffness %g Nm/rad" % self.fixed if self.fixed > 0 else "optimised presets"}, '
                           f'gravity compensation {"on" if self.gravity_on else "off"}')
        self.diag.set(OK, f'playing plan {self.plans}', self._diag_values())
        if first:
            self._tick()  # the first reference at once (a sim-time graph waits for it to start its clock)

    def _on_measurement(self, msg: JointState) -> None:
        """Take the simulator's module states; a module whose values are not finite, or whose positions
        lie beyond the motor position limit plus one spring deflection, is rejected (its last good
        state is kept and it is reported WARN), never forwarded."""
        now = self.transport.now()
        n_pos, n_vel, n_eff = len(msg.position), len(msg.velocity), len(msg.effort)
        new_pos, new_vel, new_eff = self.pos.copy(), self.vel.copy(), self.eff.copy()
        seen = set()
        for k, name in enumerate(msg.name):
            idx = self._index.get(name)
            if idx is None:
                continue
            if k < n_pos:
                new_pos[idx] = msg.position[k]
            if k < n_vel:
                new_vel[idx] = msg.velocity[k]
            if k < n_eff:
                new_eff[idx] = msg.effort[k]
            seen.add(idx // 3)
        names, pos, vel, eff = [], [], [], []
        for i in sorted(seen):
            block = slice(3 * i, 3 * i + 3)
            if not ((np.abs(new_pos[block]) <= self._measurement_range[i]).all() and np.all(np.isfinite(new_vel[block]))
                    and np.all(np.isfinite(new_eff[block]))):   # NaN fails the range test too
                self.bad_measurements[i] += 1
                self.last_bad[i] = now
                kind = 'non-finite' if not np.all(np.isfinite(new_pos[block])) or not np.all(
                    np.isfinite(new_vel[block])) or not np.all(np.isfinite(new_eff[block])) else 'out-of-range'
                self.transport.logger.warning(f'module {i + 1}: {kind} measurement rejected '
                                      f'(position {new_pos[block].tolist()}); keeping its last good state',
                                      throttle_duration_sec=1.0)
                continue
            self.pos[block], self.vel[block], self.eff[block] = new_pos[block], new_vel[block], new_eff[block]
            self.last_seen[i] = now
            for j in range(3 * i, 3 * i + 3):
                names.append(self.state_names[j])
                pos.append(self.pos[j])
                vel.append(self.vel[j])
                eff.append(self.eff[j])
        if names:
            self.state_pub.publish(joint_state_msg(names, pos, vel, eff, msg.header.stamp))

    # ------------------------------------------------------------------ playing
    def _phase(self, now: float) -> float:
        if self.holding or self.paused:
            return self.held_phase
        return now - self.play_start

    def _reference(self, phase: float) -> None:
        """Interpolate eq/preset at ``phase`` (s) into ``self._ref`` (:class:`..vsa.plan_player.PlanPlayer`)."""
        self.player.sample(phase, self.repeat, self._ref)

    def _play(self, eq: np.ndarray, preset: np.ndarray) -> None:
        """Commanded equilibria and presets (N, n) each of the current plan, and its player."""
        self.eq, self.preset = eq, preset
        self.player = PlanPlayer(self.plan_t, np.hstack([eq, preset]))

    def _tick(self) -> None:
        if self.eq is None:
            return
        state = self.lifecycle.state
        if state != ACTIVE and not (state == INACTIVE and self._sent_any):
            return          # unconfigured / finalized, or inactive before any reference: the modules are not moved
        self.ticks += 1
        self._tick_wall.append(time.monotonic())
        if len(self._tick_wall) > 400:
            del self._tick_wall[:200]
        now = self.transport.now()
        if state == ACTIVE and (not self.holding or not self._sent_any):
            self._reference(self._phase(now))
        self._send()
        self.driver.after_send()
        if self.ticks % self._diag_every == 0:
            self._publish_diagnostics(now)

    def _send(self) -> None:
        problem = command_violation(self._ref[:self.n], self._ref[self.n:], self._position_limits, self._preset_limits)
        if problem:   # never sent: repeat the last reference that passed (plans are checked too, so rare)
            self.rejected_commands += 1
            self.transport.logger.error(f'command not sent: {problem}; holding the last safe reference',
                                throttle_duration_sec=1.0)
            if not self._sent_any:
                return
            self._ref[:] = self._safe_ref
        else:
            self._safe_ref[:] = self._ref
        self._sent_any = True
        self.driver.send(self._ref)

    # ------------------------------------------------------------------ measurements of a driver
    def take_measurement(self, j: int, positions: np.ndarray) -> None:
        """Module ``j`` answered with motor 1, motor 2 and shaft positions (rad): keep and publish them
        (velocities by difference with its previous answer)."""
        now = self.transport.now()
        dt = now - self.last_seen[j]
        if np.isfinite(dt) and dt > 0:
            self.vel[3 * j:3 * j + 3] = (positions - self.pos[3 * j:3 * j + 3]) / dt
        self.pos[3 * j:3 * j + 3] = positions
        self.last_seen[j] = now
        self.module_error[j] = ''
        self.fail_count[j] = 0
        names = self.state_names[3 * j:3 * j + 3]
        self.state_pub.publish(joint_state_msg(names, positions, self.vel[3 * j:3 * j + 3], [0.0, 0.0, 0.0],
                                               self.transport.now_msg()))

    def module_failed(self, j: int, reason: str) -> None:
        """Module ``j`` did not answer (``reason``): ERROR after ``bus_failures_for_error`` in a row."""
        self.fail_count[j] += 1
        if self.fail_count[j] >= self.fail_limit and not self.module_error[j]:
            self.transport.logger.error(f'module {j + 1} (id {self.specs[j].device_id}): {reason}', throttle_duration_sec=1.0)
            self.module_error[j] = reason
        elif self.fail_count[j] < self.fail_limit:
            self.transport.logger.warning(f'module {j + 1} (id {self.specs[j].device_id}): {reason}', throttle_duration_sec=5.0)

    # ------------------------------------------------------------------ supervision
    def _slow_check(self) -> None:
        """Hold when the plan's publisher is gone; resume when it is back."""
        if self.eq is None:
            self._publish_diagnostics(self.transport.now())
            return
        publishers = self.plan_sub.get_publisher_count()
        if publishers == 0 and not self.holding:
            self.held_phase = self._phase(self.transport.now())
            self.holding = True
            self.hold_reason = 'input lost: no publisher of ' + PRESET_TRAJECTORY
            self.transport.logger.warning(f'holding the modules at the last reference sent ({self.hold_reason})')
            self.diag.set(WARN, f'HOLD at last safe reference: {self.hold_reason}', self._diag_values())
            self._publish_diagnostics(self.transport.now())
        elif publishers > 0 and self.holding:
            self.holding = False
            self.play_start = self.transport.now() - self.held_phase
            self.transport.logger.info('plan publisher back: playing again')
            self.diag.set(OK, f'playing plan {self.plans}', self._diag_values())

    def _diag_values(self) -> Dict[str, object]:
        rate = 0.0
        if len(self._tick_wall) > 10:
            span = self._tick_wall[-1] - self._tick_wall[0]
            rate = (len(self._tick_wall) - 1) / span if span > 0 else 0.0
        return {'plans': self.plans, 'ticks': self.ticks, 'rate_hz_target': self.rate_hz,
                'rate_hz_achieved_wall': rate, 'fixed_stiffness_nm_per_rad': self.fixed,
                'gravity_compensation': self.gravity_on, 'holding': self.holding,
                'lifecycle': self.lifecycle.label if hasattr(self, 'lifecycle') else 'unconfigured',
                'modules': self.mode, 'reference': self._ref.tolist(), 'clamped_references': self.clamped_refs,
                'rejected_commands': self.rejected_commands, 'rejected_inputs': self.diag.rejected,
                'rejected_measurements': int(sum(self.bad_measurements))}

    @property
    def clamped_refs(self) -> int:
        """References clamped to the firmware position limit (serial modules)."""
        return getattr(self.driver, 'clamped', 0)

    def _publish_diagnostics(self, now: float) -> None:
        level = WARN if self.holding else OK
        message = (f'HOLD at last safe reference: {self.hold_reason}' if self.holding
                   else f'playing plan {self.plans}')
        lifecycle = self.lifecycle.label if hasattr(self, 'lifecycle') else 'unconfigured'
        if lifecycle == 'inactive':
            message = ('inactive: holding the last reference sent' if self._sent_any
                       else 'inactive: not moving the modules (no reference sent yet)')
        elif lifecycle != 'active':
            level, message = WARN, f'{lifecycle}: not commanding the modules'
        if self.clamped_refs and not self.holding:
            level, message = WARN, f'{message}; {self.clamped_refs} references clamped to the position limit'
        self.diag.status = diagnostic_status(level, self.diag.name, message, '', self._diag_values())
        modules = []
        for j, spec in enumerate(self.specs):
            age = now - self.last_seen[j]
            name = f'{self.transport.node_name}: cube{j + 1}'
            hw = f'vsa_cube id {spec.device_id}'
            values = {'age_s': float(age) if np.isfinite(age) else -1.0,
                      'motor_1_rad': self.pos[3 * j], 'motor_2_rad': self.pos[3 * j + 1],
                      'shaft_rad': self.pos[3 * j + 2], 'equilibrium_ref_rad': self._ref[j],
                      'preset_ref_rad': self._ref[self.n + j]}
            if self.module_error[j] and self.driver.reports_errors:
                modules.append(diagnostic_status(ERROR, name, f'not answering: {self.module_error[j]}', hw, values))
            elif not np.isfinite(age):
                level_m = ERROR if now - self.started_at > max(2.0, 4 * self.module_timeout) else WARN
                modules.append(diagnostic_status(level_m, name, 'no measurement received yet', hw, values))
            elif now - self.last_bad[j] <= self.module_timeout:
                values['rejected_measurements'] = float(self.bad_measurements[j])
                level_m = ERROR if age > self.module_timeout else WARN
                modules.append(diagnostic_status(level_m, name, f'non-finite measurement rejected '
                                                 f'(last good one {age:.3g} s ago)', hw, values))
            elif age > self.module_timeout:
                modules.append(diagnostic_status(ERROR, name, f'not answering: no measurement for {age:.3g} s', hw,
                                                 values))
            else:
                modules.append(diagnostic_status(OK, name, 'answering', hw, values))
        self.diag.extra = modules
        self.diag.publish()

    def close(self) -> None:
        self.driver.close()


def main(argv: Optional[List[str]] = None) -> int:
    return run_node(ModuleBridge, argv, 'module_bridge')


if __name__ == '__main__':
    sys.exit(main())
