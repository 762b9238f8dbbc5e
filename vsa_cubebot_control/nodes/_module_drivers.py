"""The module bridge's two ways to drive modules, behind one interface.

:class:`ModuleDriver`: ``send(ref)`` commands every module once (``ref`` = equilibria then presets,
rad), ``after_send()`` does the tick's reading, ``close()``. :class:`SimModules` talks to
``vsa_cube_sim`` over topics; :class:`SerialModules` drives the RS-485 bus. Measurements go back
through the bridge's ``take_measurement`` / ``module_failed`` (one state of every module, kept by
the bridge for ``/joint_states`` and ``/diagnostics``).
"""

import abc
from typing import Any

import numpy as np

from ..errors import ConfigError, VsaCubebotError
from ..transport import QoS
from ..transport.messages import Clock, JointState, JointTrajectory, JointTrajectoryPoint
from ..topics import CLOCK, MODULE_COMMAND, MODULE_MEASUREMENTS



class ModuleDriver(abc.ABC):
    """What the bridge's tick needs of the modules."""

    #: True when a failing module is reported by its driver (bus errors), not only by silence.
    reports_errors = False

    @abc.abstractmethod
    def send(self, ref: np.ndarray) -> None:
        """Command every module: ``ref[:n]`` equilibria, ``ref[n:]`` presets (rad)."""

    def after_send(self) -> None:
        """The tick's reading, if the driver reads in the tick."""

    def close(self) -> None:
        """Release the device."""


class SimModules(ModuleDriver):
    """``vsa_cube_sim`` over topics: ``/vsa_cubes/command`` out, ``/vsa_cube_sim/measurements`` in."""

    def __init__(self, bridge: Any, use_sim_time: bool) -> None:
        transport = bridge.transport
        self.transport = transport
        self.pub = transport.create_publisher(JointTrajectory, MODULE_COMMAND, QoS.COMMAND)
        self.cmd = JointTrajectory(joint_names=list(bridge.plan_names),
                                   points=[JointTrajectoryPoint(positions=[0.0] * (2 * bridge.n))])
        transport.create_subscription(JointState, MODULE_MEASUREMENTS, bridge._on_measurement, QoS.STREAM)
        if use_sim_time:
            # Sim time stands still until the simulator has our first reference: repeat it on
            # every (idle) /clock at time 0 until measurements arrive (messages before the simulator's
            # subscription matched are lost: command QoS is volatile).
            transport.create_subscription(Clock, CLOCK, bridge._on_clock, QoS.CLOCK_SUB)

    def send(self, ref: np.ndarray) -> None:
        self.cmd.points[0].positions = ref.tolist()
        self.cmd.header.stamp = self.transport.now_msg()
        self.pub.publish(self.cmd)


class SerialModules(ModuleDriver):
    """The RS-485 bus (:class:`..vsa.bus.ModuleBus`): one SET_POS_STIFF per module per tick, with
    the equilibrium clamped to the firmware position limit (counted in ``clamped``), and one
    GET_MEASUREMENTS per tick, round-robin."""

    reports_errors = True

    def __init__(self, bridge: Any, port: str, baudrate: int, timeout_s: float) -> None:
        from ..vsa.bus import ModuleBus  # deferred: pyserial is needed for modules:=serial only
        if not port:
            raise ConfigError('module_bridge port', "'' : modules:=serial needs port:=/dev/ttyUSB0 (or a pty)")
        self.bridge = bridge
        self.specs = bridge.specs
        self.n = len(self.specs)
        self.clamped = 0
        self._next = 0
        self.bus = ModuleBus(port, baudrate=int(baudrate), timeout=float(timeout_s), retries=0,
                             limits={s.device_id: s.limits for s in self.specs})
        for j, spec in enumerate(self.specs):
            try:
                self.bus.activate(spec.device_id, True)
            except VsaCubebotError as exc:
                bridge.module_failed(j, str(exc))

    def send(self, ref: np.ndarray) -> None:
        for j, spec in enumerate(self.specs):
            eq, preset = float(ref[j]), float(ref[self.n + j])
            room = spec.position_limit - preset
            if abs(eq) > room:
                eq = float(np.clip(eq, -room, room))
                self.clamped += 1
            try:
                self.bus.set_pos_stiff(spec.device_id, eq, preset)
            except VsaCubebotError as exc:
                self.bridge.module_failed(j, str(exc))

    def after_send(self) -> None:
        j = self._next
        self._next = (j + 1) % self.n
        try:
            m = self.bus.get_measurements(self.specs[j].device_id)
        except VsaCubebotError as exc:
            self.bridge.module_failed(j, str(exc))
            return
        self.bridge.take_measurement(j, np.array([m.motor_1, m.motor_2, m.shaft]))

    def close(self) -> None:
        self.bus.close()
