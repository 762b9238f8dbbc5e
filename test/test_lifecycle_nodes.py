"""The managed nodes: lifecycle state machine, and the commands of module_bridge and
cartesian_stiffness_servo around every transition (issue 15 item 1).

The state machine is checked edge by edge against rcl_lifecycle's default one (the table is
also compared with a real rclpy ``LifecycleNode`` in test_ros2_lifecycle.py). The nodes run
in-process on the dds transport with ``autostart:=false``; the bridge's clock is set by the
test and its module commands are taken from its driver; the servo is driven with joint states
of the simulated arm and its torque commands are taken from its publisher.
"""

import math
import time

import numpy as np
import pinocchio as pin
import pytest

from vsa_cubebot_control.arm_setup import load_arm
from vsa_cubebot_control.errors import InputError
from vsa_cubebot_control.nodes._joint_names import preset_names, shaft_names
from vsa_cubebot_control.nodes._trajectory_msgs import trajectory_msg
from vsa_cubebot_control.sim.torque_arm import TorqueArmSim
from vsa_cubebot_control.transport import create_transport
from vsa_cubebot_control.transport import lifecycle as lc
from vsa_cubebot_control.transport.messages import Header, JointState, Time
from proc_util import fresh_domain

DOMAIN = fresh_domain()


# ---------------------------------------------------------------- the state machine
def test_requests_move_through_the_transition_states_to_the_primary_ones():
    calls = []
    machine = lc.LifecycleStateMachine({name: (lambda prev, n=name: calls.append((n, prev)) or True)
                                        for name in ('configure', 'activate', 'deactivate', 'cleanup', 'shutdown')})
    assert machine.state == lc.UNCONFIGURED
    assert [e.label for e in machine.available_transitions()] == ['configure', 'shutdown']
    for label, goal in (('configure', lc.INACTIVE), ('activate', lc.ACTIVE), ('deactivate', lc.INACTIVE),
                        ('cleanup', lc.UNCONFIGURED), ('configure', lc.INACTIVE), ('shutdown', lc.FINALIZED)):
        assert machine.trigger(label=label) == lc.SUCCESS
        assert machine.state == goal, label
    assert calls == [('configure', 1), ('activate', 2), ('deactivate', 3), ('cleanup', 2), ('configure', 1),
                     ('shutdown', 2)]
    # each request is two edges: into the transition state, and its result (ids of lifecycle_msgs)
    assert [(e.id, e.label) for e in machine.history[:4]] == [(1, 'configure'), (10, 'transition_success'),
                                                             (3, 'activate'), (30, 'transition_success')]
    assert machine.available_transitions() == []
    with pytest.raises(InputError, match='finalized'):
        machine.trigger(label='configure')


@pytest.mark.parametrize('start, request_, failed_to', [
    (lc.UNCONFIGURED, 'configure', lc.UNCONFIGURED), (lc.INACTIVE, 'activate', lc.INACTIVE),
    (lc.ACTIVE, 'deactivate', lc.ACTIVE), (lc.INACTIVE, 'cleanup', lc.INACTIVE),
    (lc.ACTIVE, 'shutdown', lc.FINALIZED)])
def test_a_failing_callback_returns_to_the_state_rcl_lifecycle_defines(start, request_, failed_to):
    machine = lc.LifecycleStateMachine({request_: lambda prev: False})
    machine.state = start
    assert machine.trigger(label=request_) == lc.FAILURE
    assert machine.state == failed_to


@pytest.mark.parametrize('error_result, final', [(True, lc.UNCONFIGURED), (False, lc.FINALIZED)])
def test_a_raising_callback_goes_through_errorprocessing(error_result, final):
    errors, seen = [], []

    def boom(prev):
        raise RuntimeError('drive not ready')
    machine = lc.LifecycleStateMachine({'activate': boom, 'error': lambda prev: seen.append(prev) or error_result},
                                       on_callback_error=lambda name, exc: errors.append((name, str(exc))))
    machine.state = lc.INACTIVE
    assert machine.trigger(label='activate') == lc.ERROR
    assert machine.state == final
    assert errors == [('activate', 'drive not ready')] and seen == [lc.INACTIVE]
    assert [e.goal for e in machine.history] == [lc.ACTIVATING, lc.ERRORPROCESSING, final]


def test_transition_by_id_and_unknown_requests():
    machine = lc.LifecycleStateMachine()
    assert machine.find(transition_id=1).label == 'configure'
    assert machine.find(transition_id=3) is None              # activate is not available when unconfigured
    assert machine.find(label='shutdown').id == 5             # shutdown's id depends on the state (5, 6, 7)
    machine.trigger(transition_id=1)
    assert machine.find(label='shutdown').id == 6
    for bad in ('transition_success', 'fly'):
        with pytest.raises(InputError, match='inactive'):
            machine.trigger(label=bad)
    with pytest.raises(InputError, match='lifecycle callbacks'):
        lc.LifecycleStateMachine({'on_activate': lambda prev: True})
    # a callback returning something that is not a result counts as an error (as rclpy's TypeError)
    bad_return = lc.LifecycleStateMachine({'activate': lambda prev: 'yes'})
    bad_return.state = lc.INACTIVE
    assert bad_return.trigger(label='activate') == lc.ERROR and bad_return.state == lc.UNCONFIGURED


# ---------------------------------------------------------------- module_bridge
N = 4


def _plan_msg(period_points=40):
    t = np.arange(period_points) * 0.1
    q = np.column_stack([0.2 * np.sin(t), 1.2 + 0.1 * np.cos(t), -1.64 + 0 * t, -1.77 + 0.2 * np.sin(t)])
    return trajectory_msg(shaft_names() + preset_names(), t, np.hstack([q, np.full((len(t), N), 0.5)]))


@pytest.fixture
def bridge():
    from vsa_cubebot_control.nodes.module_bridge import ModuleBridge
    tr = create_transport('module_bridge', backend='dds', domain_id=DOMAIN,
                          parameter_overrides=['autostart:=false', 'gravity_compensation:=false'])
    clock = [1000.0]
    tr.now = lambda: clock[0]           # the test's clock (the bridge reads only transport.now())
    node = ModuleBridge(tr)
    sent = []
    node.driver.send = lambda ref: sent.append(np.array(ref))
    node._on_plan(_plan_msg())

    def ticks(n):
        """n ticks of 5 ms; returns the references sent meanwhile."""
        k = len(sent)
        for _ in range(n):
            clock[0] += 0.005
            node._tick()
        return np.array(sent[k:]).reshape(-1, 2 * N)
    events = []
    node.lifecycle.events.publish = lambda msg: events.append((msg.start_state.label, msg.goal_state.label))
    yield node, ticks, events
    tr.shutdown()


def test_bridge_unconfigured_and_inactive_never_move_the_modules(bridge):
    node, ticks, _ = bridge
    assert node.lifecycle.label == 'unconfigured'
    assert len(ticks(100)) == 0                       # a plan is there, but nothing is sent
    node.lifecycle.trigger('configure')
    assert node.lifecycle.label == 'inactive'
    assert len(ticks(100)) == 0                       # inactive before any reference: still nothing


def test_bridge_activate_deactivate_activate_holds_and_resumes_without_a_jump(bridge):
    node, ticks, events = bridge
    node.lifecycle.trigger('configure')
    node.lifecycle.trigger('activate')
    played = ticks(200)                               # 1 s of the plan from phase 0
    first = node.player.sample(0.005, True, np.zeros(2 * N))
    np.testing.assert_allclose(played[0], first, atol=1e-12)
    step = np.abs(np.diff(played, axis=0)).max()      # the plan's own largest change per tick
    assert step > 1e-4
    node.lifecycle.trigger('deactivate')
    held = ticks(200)
    assert len(held) == 200 and np.ptp(held, axis=0).max() == 0.0     # the last reference, repeated
    np.testing.assert_array_equal(held[0], played[-1])
    node.lifecycle.trigger('activate')
    resumed = ticks(200)
    # resumes where it stood: the first new reference is one tick on from the held one
    assert np.abs(resumed[0] - held[-1]).max() <= 1.01 * step
    assert np.abs(np.diff(resumed, axis=0)).max() <= 1.01 * step
    assert np.ptp(resumed[:, 0]) > 1e-3               # and plays on
    assert ('inactive', 'activating') in events and ('deactivating', 'inactive') in events


def test_bridge_cleanup_and_shutdown_stop_commanding(bridge):
    node, ticks, _ = bridge
    node.lifecycle.trigger('configure')
    node.lifecycle.trigger('activate')
    assert len(ticks(20)) == 20
    node.lifecycle.trigger('deactivate')
    node.lifecycle.trigger('cleanup')
    assert node.lifecycle.label == 'unconfigured' and len(ticks(50)) == 0
    node.lifecycle.trigger('shutdown')
    assert node.lifecycle.label == 'finalized' and len(ticks(50)) == 0
    assert 'finalized' in node.diag.status.message


# ---------------------------------------------------------------- cartesian_stiffness_servo
class ServoRig:
    """The servo node in-process, fed the joint states of the simulated K-1607 (1 kHz)."""

    def __init__(self, ramp_s=0.3):
        from vsa_cubebot_control.nodes.cartesian_stiffness_servo import CartesianStiffnessServoNode
        self.arm = load_arm('k1607')
        self.tr = create_transport('cartesian_stiffness_servo', backend='dds', domain_id=DOMAIN,
                                   parameter_overrides=['autostart:=false', f'activation_ramp_s:={ramp_s}',
                                                        'torque_rate_limit:=.inf'])
        self.clock_ns = [2_000_000_000_000_000_000]
        self.tr.now_ns = lambda: self.clock_ns[0]
        self.node = CartesianStiffnessServoNode(self.tr)
        self.commands = []
        self.node.cmd_pub.publish = lambda msg: self.commands.append(np.array(msg.data))
        self.sim = TorqueArmSim(self.arm.robot, dt=0.001, q0=self.arm.configurations['figure3'],
                                friction=self.arm.friction)
        self.data = self.arm.robot.model.createData()
        self.q, self.v = [], []

    def run(self, seconds, push=None):
        """``seconds`` of 1 ms cycles: joint state -> node -> (its command or zero torque) -> sim."""
        k = len(self.commands)
        out = []
        for _ in range(int(round(seconds / 0.001))):
            if push is not None:
                self.sim.qdot += push
                push = None
            self.clock_ns[0] += 1_000_000
            msg = JointState(header=Header(stamp=Time(sec=0, nanosec=0)), name=list(self.node.joints),
                             position=self.sim.q.tolist(), velocity=self.sim.qdot.tolist())
            before = len(self.commands)
            self.node._on_joint_state(msg)
            tau = self.commands[-1] if len(self.commands) > before else np.zeros(7)
            out.append((self.sim.q.copy(), self.sim.qdot.copy(), tau if len(self.commands) > before else None))
            self.sim.step(tau)
        return out, self.commands[k:]

    def trigger(self, label):
        """A lifecycle request; the node's freshness check runs on wall time, the rig's joint states on
        sim time: the last state counts as just arrived (it is, in sim time)."""
        self.node._last_state_mono = time.monotonic()
        return self.node.lifecycle.trigger(label)

    def hold_torque(self, q, v):
        return pin.computeGeneralizedGravity(self.arm.robot.model, self.data, q) - self.arm.joint_damping * v

    def pose(self):
        self.node.servo.kin.update(self.sim.q)
        return self.node.servo.kin.p.copy()

    def close(self):
        self.tr.shutdown()


@pytest.fixture
def rig():
    r = ServoRig()
    yield r
    r.close()


def test_servo_every_transition_and_its_torques(rig):
    node = rig.node
    # unconfigured: joint states arrive, no torque command at all (the arm is not commanded)
    out, cmds = rig.run(0.05)
    assert node.lifecycle.label == 'unconfigured' and cmds == []
    # configure -> inactive: gravity compensation + joint damping only, exactly (independent model)
    node.lifecycle.trigger('configure')
    out, cmds = rig.run(0.3, push=0.2)                  # pushed while held
    more, cmds_more = rig.run(0.04, push=0.1)           # pushed again: still moving at activation
    out, cmds = out + more, cmds + cmds_more
    assert len(cmds) == len(out)
    for q, v, tau in out:
        np.testing.assert_allclose(tau, rig.hold_torque(q, v), atol=1e-9)
    assert np.abs(out[-1][1]).max() > 0.02
    # activate: target = the current pose, the stiffness ramps up, the torque continues
    p_act = rig.pose()
    assert rig.trigger('activate') == lc.SUCCESS
    out2, cmds2 = rig.run(1.0)
    both = np.array(cmds[-20:] + cmds2)
    steps = np.abs(np.diff(both, axis=0)).max(axis=1)
    before = steps[:19].max()
    print(f'servo node: largest torque change per 1 ms cycle {steps[19:].max():.4f} Nm after activate, '
          f'{before:.4f} Nm while held just before')
    assert steps[19:].max() <= max(2.0 * before, 0.05)
    np.testing.assert_allclose(node.servo.p_d, p_act, atol=2e-3)   # one cycle of motion at most
    assert np.linalg.norm(rig.pose() - p_act) < 5e-3
    assert node.servo.stiffness_scale == 1.0 and node.servo.status.mode == 'servo'
    # deactivate -> gravity + damping again, the arm stays where it is
    node.lifecycle.trigger('deactivate')
    p_held = rig.pose()
    out3, cmds3 = rig.run(0.5)
    for q, v, tau in out3:
        np.testing.assert_allclose(tau, rig.hold_torque(q, v), atol=1e-9)
    assert np.linalg.norm(rig.pose() - p_held) < 1e-3
    # cleanup -> no commands; shutdown -> finalized, no commands
    node.lifecycle.trigger('cleanup')
    _, cmds4 = rig.run(0.05)
    assert cmds4 == [] and node.lifecycle.label == 'unconfigured'
    node.lifecycle.trigger('shutdown')
    _, cmds5 = rig.run(0.05)
    assert cmds5 == [] and node.lifecycle.label == 'finalized'


def test_servo_activate_fails_back_to_inactive_without_a_valid_joint_state(rig):
    node = rig.node
    node.lifecycle.trigger('configure')
    assert node.lifecycle.trigger('activate') == lc.FAILURE          # no joint state yet
    assert node.lifecycle.label == 'inactive'
    rig.run(0.02)
    node._last_state_mono = -math.inf                                 # the last one is now stale
    assert node.lifecycle.trigger('activate') == lc.FAILURE and node.lifecycle.label == 'inactive'
    rig.run(0.02)
    assert rig.trigger('activate') == lc.SUCCESS and node.lifecycle.label == 'active'   # fresh


def test_servo_autostart_activates_at_the_first_accepted_joint_state():
    from vsa_cubebot_control.nodes.cartesian_stiffness_servo import CartesianStiffnessServoNode
    tr = create_transport('cartesian_stiffness_servo', backend='dds', domain_id=DOMAIN)
    try:
        node = CartesianStiffnessServoNode(tr)
        assert node.lifecycle.label == 'inactive'                     # configured at start
        arm = load_arm('k1607')
        bad = JointState(name=list(node.joints), position=[math.nan] * 7, velocity=[0.0] * 7)
        node._on_joint_state(bad)
        assert node.lifecycle.label == 'inactive'                     # a NaN state is not accepted
        good = JointState(name=list(node.joints), position=list(arm.configurations['figure3']), velocity=[0.0] * 7)
        node._on_joint_state(good)
        assert node.lifecycle.label == 'active'
    finally:
        tr.shutdown()
