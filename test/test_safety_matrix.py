"""Issue 14: the bad-input matrix. Every input topic of every node, the same classes of attack.

Attacks: NaN, Inf, 1e300, wrong lengths, unknown names, empty, undecodable bytes, future and past
stamps, bursts. Each (input, attack) has its expected outcome:

- ``rejected``: the node counts it (the named counter on /diagnostics grows), keeps running and
  keeps its last safe output (checked per node: the latched plan is not replaced, commands and
  states stay finite and within limits);
- ``fallback``: the servo's joint states with non-physical values: gravity + damping
  (``fallback_cycles`` grows, the reason names the value), still finite and within the limits;
- ``unused``: the field attacked plays no role for that input (e.g. a plan's header stamp: plans
  play from their arrival); the node must still keep running with a safe output;
- ``n/a``: the message type has no such field (a PoseStamped has no length).

One process per node, shared by all its cases (module-scoped fixtures). Wire-level: every attack
is published as raw CDR bytes (``publish_serialized``), as a foreign writer would.
"""

import math
import time

import numpy as np
import pytest

from graph_util import Probe, spawn_node
from proc_util import fresh_domain, make_env, stop
from vsa_cubebot_control.nodes._joint_names import module_state_names, preset_names, shaft_names, stiffness_names
from vsa_cubebot_control.nodes._trajectory_msgs import trajectory_msg
from vsa_cubebot_control.transport import QoS
from vsa_cubebot_control.transport import messages as m

pytestmark = [pytest.mark.integration, pytest.mark.slow]
ATTACKS = ('nan', 'inf', 'huge', 'wrong_length', 'unknown_name', 'empty', 'undecodable', 'future_stamp',
           'past_stamp', 'burst')
MARK = 'QQQQ'


def undecodable(msg):
    """CDR that DDS takes (well-formed for the type) but that does not decode: a string field holding
    bytes that are not UTF-8, as a foreign writer with another idea of the type could send."""
    data = m.serialize(msg)
    assert data.count(MARK.encode()) == 1
    return [data.replace(MARK.encode(), b'\xff\xfe\xfd\xfc')]
BURST = 300


def now_time(offset_s=0.0):
    ns = time.time_ns() + int(offset_s * 1e9)
    return m.Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def ser(msg):
    return m.serialize(msg)


BAD_VALUES = {'nan': math.nan, 'inf': math.inf, 'huge': 1e300}


def stamped_attack(kind, msg, put_bad, burst):
    """The attacks every stamped input shares, on the good ``msg``: ``put_bad(msg, value)`` writes a
    NaN, inf or huge value into one field; a header stamp 100 s ahead or behind; ``burst(msg)``
    gives the burst's samples; an undecodable frame_id. Serialized samples; any other kind (e.g.
    'good') sends ``msg`` as it is."""
    if kind in BAD_VALUES:
        put_bad(msg, BAD_VALUES[kind])
    elif kind in ('future_stamp', 'past_stamp'):
        msg.header.stamp = now_time(+100.0 if kind == 'future_stamp' else -100.0)
    elif kind == 'burst':
        return burst(msg)
    elif kind == 'undecodable':
        msg.header.frame_id = MARK
        return undecodable(msg)
    return [ser(msg)]


def burst_of(put_nan):
    """A burst: BURST copies of the message after ``put_nan(msg)``."""
    def burst(msg):
        put_nan(msg)
        return [ser(msg)] * BURST
    return burst


# ------------------------------------------------------------------ inputs: good message + attacks
def eq_plan():
    t = np.arange(12) * 0.5
    q = np.column_stack([0.1 * np.sin(t), 1.2 + 0.05 * np.cos(t), -1.6 + 0.0 * t, -1.7 + 0.1 * np.sin(t)])
    return t, q


def trajectory_attack(names, values_fn, kind):
    """Attacks on a JointTrajectory plan/command with joint ``names`` and good values ``values_fn()``."""
    t, v = values_fn()
    msg = trajectory_msg(names, t, v)
    if kind == 'wrong_length':
        msg.points[0].positions = msg.points[0].positions[:-1]
    elif kind == 'unknown_name':
        msg.joint_names = list(msg.joint_names[:-1]) + ['intruder_joint']
    elif kind == 'empty':
        msg = m.JointTrajectory()
    else:
        return stamped_attack(kind, msg, lambda msg, x: msg.points[len(t) // 2].positions.__setitem__(1, x),
                              burst_of(lambda msg: msg.points[0].positions.__setitem__(0, math.nan)))
    return [ser(msg)]


def plan_outcome(kind):
    return {'undecodable': ('rejected', 'malformed_samples'), 'future_stamp': ('unused', None),
            'past_stamp': ('unused', None)}.get(kind, ('rejected', 'rejected_inputs'))


def command_values():
    return np.array([0.0]), np.array([[0.0, 1.2, -1.6, -1.7, 0.5, 0.5, 0.5, 0.5]])


def measurement_attack(kind):
    names = module_state_names(4)
    pos = [0.1] * 12
    msg = m.JointState(header=m.Header(stamp=now_time()), name=list(names), position=list(pos),
                       velocity=[0.0] * 12, effort=[0.0] * 12)
    if kind == 'wrong_length':
        msg.velocity = [0.0] * 5
        msg.position[2] = math.nan            # and a bad value where a value is present
    elif kind == 'unknown_name':
        msg.name = ['intruder'] * 12
    elif kind == 'empty':
        msg = m.JointState()
    else:
        return stamped_attack(kind, msg, lambda msg, x: msg.position.__setitem__(2, x),
                              burst_of(lambda msg: msg.position.__setitem__(2, math.nan)))
    return [ser(msg)]


def measurement_outcome(kind):
    return {'undecodable': ('rejected', 'malformed_samples'), 'unknown_name': ('unused', None),
            'empty': ('unused', None), 'future_stamp': ('unused', None), 'past_stamp': ('unused', None)
            }.get(kind, ('rejected', 'rejected_measurements'))


K1607 = [f'joint{i}' for i in range(1, 8)]
FIGURE3 = [0.0, -0.97810, 0.0, -0.87510, 0.0, -1.28849, 0.0]


def joint_state_attack(kind):
    msg = m.JointState(header=m.Header(stamp=now_time()), name=list(K1607), position=list(FIGURE3),
                       velocity=[0.0] * 7, effort=[0.0] * 7)
    if kind == 'wrong_length':
        msg.position = msg.position[:5]
    elif kind == 'unknown_name':
        msg.name = K1607[:6] + ['intruder']
    elif kind == 'empty':
        msg = m.JointState()
    else:
        return stamped_attack(kind, msg, lambda msg, x: msg.position.__setitem__(3, x), future_stamped_burst)
    return [ser(msg)]


def future_stamped_burst(msg):
    """BURST samples, each stamped 100 s ahead when it is made."""
    msgs = []
    for _ in range(BURST):
        msg.header.stamp = now_time(+100.0)
        msgs.append(ser(msg))
    return msgs


def joint_state_outcome(kind):
    return {'nan': ('fallback', 'fallback_cycles'), 'inf': ('fallback', 'fallback_cycles'),
            'huge': ('fallback', 'fallback_cycles'), 'undecodable': ('rejected', 'malformed_samples'),
            'future_stamp': ('rejected', 'future_stamps'), 'past_stamp': ('rejected', 'old_stamps'),
            'burst': ('rejected', 'future_stamps')}.get(kind, ('rejected', 'bad_messages'))


def pose_attack(kind):
    msg = m.PoseStamped(header=m.Header(frame_id='base_link', stamp=now_time()),
                        pose=m.Pose(position=m.Point(x=0.5, y=0.1, z=0.8), orientation=m.Quaternion(w=1.0)))
    if kind == 'unknown_name':
        msg.header.frame_id = 'intruder_frame'
    elif kind == 'empty':
        msg = m.PoseStamped(pose=m.Pose(orientation=m.Quaternion(w=0.0)))     # a zero quaternion
    elif kind == 'wrong_length':   # a pose has no length
        return None
    else:
        return stamped_attack(kind, msg, lambda msg, x: setattr(msg.pose.position, 'y', x),
                              burst_of(lambda msg: setattr(msg.pose.position, 'x', math.nan)))
    return [ser(msg)]


def pose_outcome(kind):
    return {'undecodable': ('rejected', 'malformed_samples'), 'future_stamp': ('unused', None),
            'past_stamp': ('unused', None), 'wrong_length': ('n/a', None)}.get(kind, ('rejected', 'bad_messages'))


def labelled(data):
    return m.Float64MultiArray(layout=m.MultiArrayLayout(dim=[m.MultiArrayDimension(label=MARK, size=len(data),
                                                                                      stride=len(data))]), data=data)


def array_attack(kind, good, bad_index, burst_value):
    """The attacks every Float64MultiArray input shares, on a message of ``good`` values: a NaN,
    inf or huge entry at ``bad_index``, one entry short, empty, a burst of ``burst_value``, an
    undecodable sample. Serialized samples; any other kind sends ``good`` as it is."""
    data = list(good)
    if kind in BAD_VALUES:
        data[bad_index] = BAD_VALUES[kind]
    elif kind == 'wrong_length':
        data = data[:-1]
    elif kind == 'empty':
        data = []
    elif kind == 'burst':
        return [ser(m.Float64MultiArray(data=[burst_value] * len(good)))] * BURST
    elif kind == 'undecodable':
        return undecodable(labelled(data))
    return [ser(m.Float64MultiArray(data=data))]


def stiffness_attack(kind):
    if kind in ('unknown_name', 'future_stamp', 'past_stamp'):
        return None
    return array_attack(kind, [12000.0] * 3 + [1200.0] * 3, 2, 1e308)


def stiffness_outcome(kind):
    if kind in ('unknown_name', 'future_stamp', 'past_stamp'):
        return ('n/a', None)
    return ('rejected', 'malformed_samples') if kind == 'undecodable' else ('rejected', 'bad_messages')


def effort_attack(kind):
    data = [0.0] * 7
    if kind == 'unknown_name':     # a layout label that is not a stamp: not used for safety
        msg = m.Float64MultiArray(layout=m.MultiArrayLayout(dim=[m.MultiArrayDimension(label='intruder', size=7,
                                                                                          stride=7)]), data=data)
        return [ser(msg)]
    if kind in ('future_stamp', 'past_stamp'):   # the latency label (not a header) far off
        sec = time.time() + (100.0 if kind == 'future_stamp' else -100.0)
        msg = m.Float64MultiArray(layout=m.MultiArrayLayout(dim=[m.MultiArrayDimension(
            label=f'joints stamp={int(sec)}.000000000', size=7, stride=7)]), data=data)
        return [ser(msg)]
    return array_attack(kind, data, 1, 1e300)


def effort_outcome(kind):
    if kind in ('unknown_name', 'future_stamp', 'past_stamp'):
        return ('unused', None)
    return ('rejected', 'malformed_samples') if kind == 'undecodable' else ('rejected', 'rejected_commands')


# ------------------------------------------------------------------ node harnesses
class Harness:
    """One node process, a probe that feeds it and reads its outputs and /diagnostics."""

    def __init__(self, node, params, diag_prefix, inputs, outputs):
        domain = fresh_domain()    # one domain per node: no node feeds another
        self.proc = spawn_node(make_env(domain), node, *params)
        self.probe = Probe(domain, f'matrix_probe_{node}')
        self.node, self.diag_prefix = node, diag_prefix
        self.pubs = {topic: self.probe.t.create_publisher(cls, topic, qos) for topic, cls, qos in inputs}
        for topic, cls, qos in outputs:
            self.probe.listen(cls, topic, qos)
        self.probe.listen_diagnostics()

    def counters(self):
        out = {}
        for name, statuses in self.probe.diag.items():
            if name.startswith(self.diag_prefix):
                for kv in statuses[-1].values:
                    try:
                        out[kv.key] = out.get(kv.key, 0) + float(kv.value)
                    except ValueError:
                        pass
        return out

    def ready(self, topic):
        pub = self.pubs[topic]
        assert self.probe.wait(lambda: pub.get_subscription_count() > 0, 60), f'{self.node} not subscribed to {topic}'

    def send(self, topic, payloads):
        pub = self.pubs[topic]
        self.ready(topic)
        for data in payloads:
            pub.publish_serialized(data)

    def wait(self, predicate, timeout=20.0):
        return self.probe.wait(predicate, timeout)

    def close(self):
        self.probe.close()
        code, _, err = stop(self.proc, timeout=30)
        assert code == 0 and 'Traceback' not in err, err[-3000:]


def run_case(h, topic, payloads, outcome, safe, before_hook=None):
    expected, counter = outcome
    if expected == 'n/a':
        assert payloads is None
        return
    assert h.wait(lambda: counter is None or counter in h.counters(), 30), (counter, h.counters())
    before = h.counters().get(counter, 0) if counter else 0
    if before_hook:
        before_hook()
    seen = {name: len(v) for name, v in h.probe.diag.items()}
    h.send(topic, payloads)
    if expected == 'fallback':    # the reason names the bad value (not the watchdog's later 'no joint state')
        def named():
            for name, statuses in h.probe.diag.items():
                for st in statuses[seen.get(name, 0):]:
                    reason = {kv.key: kv.value for kv in st.values}.get('reason', '')
                    if 'NaN or inf' in reason or 'URDF limits' in reason:
                        return True
            return False
        assert h.wait(named, 20), 'no fallback naming the non-physical joint state'
    if expected in ('rejected', 'fallback'):
        assert h.wait(lambda: h.counters().get(counter, 0) > before, 20), (counter, before, h.counters())
    else:
        h.wait(lambda: False, 0.5)
    assert h.proc.poll() is None, f'{h.node} died'
    safe()


# ------------------------------------------------------------------ planning nodes
@pytest.fixture(scope='module')
def optimizer():
    h = Harness('stiffness_optimizer', [], 'stiffness_optimizer', [(EQ, m.JointTrajectory, QoS.PLAN)],
                [(STIFF, m.JointTrajectory, QoS.PLAN)])
    h.send(EQ, [ser(trajectory_msg(shaft_names(), *eq_plan()))])
    assert h.wait(lambda: h.probe.count(STIFF) == 1, 60)
    yield h
    h.close()


EQ, STIFF, PRESET = '/circle/equilibrium_trajectory', '/circle/stiffness_trajectory', '/circle/preset_trajectory'


@pytest.mark.parametrize('kind', ATTACKS)
def test_stiffness_optimizer_equilibrium_trajectory(optimizer, kind):
    good = optimizer.probe.msgs[STIFF][0]

    def safe():   # the latched output is still the good plan's (stamps excepted for 'unused' re-plans)
        last = optimizer.probe.msgs[STIFF][-1]
        assert [list(p.positions) for p in last.points] == [list(p.positions) for p in good.points]
    run_case(optimizer, EQ, trajectory_attack(shaft_names(), eq_plan, kind), plan_outcome(kind), safe)


@pytest.fixture(scope='module')
def lookup():
    h = Harness('preset_lookup', [], 'preset_lookup', [(STIFF, m.JointTrajectory, QoS.PLAN)],
                [(PRESET, m.JointTrajectory, QoS.PLAN)])
    h.send(STIFF, [ser(trajectory_msg(shaft_names() + stiffness_names(), *stiff_plan()))])
    assert h.wait(lambda: h.probe.count(PRESET) == 1, 60)
    yield h
    h.close()


def stiff_plan():
    t, q = eq_plan()
    return t, np.hstack([q, np.full_like(q, 5.0)])


@pytest.mark.parametrize('kind', ATTACKS)
def test_preset_lookup_stiffness_trajectory(lookup, kind):
    good = lookup.probe.msgs[PRESET][0]

    def safe():
        last = lookup.probe.msgs[PRESET][-1]
        assert [list(p.positions) for p in last.points] == [list(p.positions) for p in good.points]
    run_case(lookup, STIFF, trajectory_attack(shaft_names() + stiffness_names(), stiff_plan, kind),
             plan_outcome(kind), safe)


# ------------------------------------------------------------------ module_bridge
CMD, MEAS = '/vsa_cubes/command', '/vsa_cube_sim/measurements'


def preset_plan():
    t, q = eq_plan()
    return t, np.hstack([q, np.full_like(q, 0.5)])


@pytest.fixture(scope='module')
def bridge():
    h = Harness('module_bridge', ['gravity_compensation:=false'], 'module_bridge',
                [(PRESET, m.JointTrajectory, QoS.PLAN), (MEAS, m.JointState, QoS.STREAM)],
                [(CMD, m.JointTrajectory, QoS.COMMAND)])
    h.send(PRESET, [ser(trajectory_msg(shaft_names() + preset_names(), *preset_plan()))])
    assert h.wait(lambda: h.probe.count(CMD) > 10, 60)
    yield h
    h.close()


def bridge_safe(h):
    def safe():
        n = h.probe.count(CMD)
        assert h.wait(lambda: h.probe.count(CMD) > n + 5, 10)          # still commanding
        recent = np.array([p.points[0].positions for p in h.probe.msgs[CMD][-5:]])
        assert np.all(np.isfinite(recent)) and np.allclose(recent[:, 4:], 0.5)   # the good plan's presets
        _, q = eq_plan()
        assert np.all(recent[:, :4] >= q.min(axis=0) - 1e-9) and np.all(recent[:, :4] <= q.max(axis=0) + 1e-9)
    return safe


@pytest.mark.parametrize('kind', ATTACKS)
def test_module_bridge_preset_trajectory(bridge, kind):
    run_case(bridge, PRESET, trajectory_attack(shaft_names() + preset_names(), preset_plan, kind),
             plan_outcome(kind), bridge_safe(bridge))


@pytest.mark.parametrize('kind', ATTACKS)
def test_module_bridge_measurements(bridge, kind):
    run_case(bridge, MEAS, measurement_attack(kind), measurement_outcome(kind), bridge_safe(bridge))


# ------------------------------------------------------------------ vsa_cube_sim
@pytest.fixture(scope='module')
def cube_sim():
    h = Harness('vsa_cube_sim', [], 'vsa_cube_sim', [(CMD, m.JointTrajectory, QoS.COMMAND)],
                [(MEAS, m.JointState, QoS.STREAM)])
    h.send(CMD, [ser(trajectory_msg(shaft_names() + preset_names(), *command_values()))])
    assert h.wait(lambda: h.probe.count(MEAS) > 10, 60)
    yield h
    h.close()


@pytest.mark.parametrize('kind', ATTACKS)
def test_vsa_cube_sim_command(cube_sim, kind):
    def safe():
        n = cube_sim.probe.count(MEAS)
        assert cube_sim.wait(lambda: cube_sim.probe.count(MEAS) > n + 5, 10)
        last = cube_sim.probe.msgs[MEAS][-1]
        assert np.all(np.isfinite(last.position)) and np.all(np.abs(last.position) < 3.0)
    payloads = trajectory_attack(shaft_names() + preset_names(), command_values, kind)
    outcome = plan_outcome(kind)
    if kind == 'wrong_length':   # a one-point command: its only point loses a value
        outcome = ('rejected', 'rejected_inputs')
    run_case(cube_sim, CMD, payloads, outcome, safe)


# ------------------------------------------------------------------ cartesian_stiffness_servo
EFFORT = '/effort_controller/commands'


@pytest.fixture(scope='module')
def servo():
    h = Harness('cartesian_stiffness_servo', ['stale_timeout:=0.2'], 'cartesian_stiffness_servo',
                [('/joint_states', m.JointState, QoS.STREAM),
                 ('/cartesian_stiffness_servo/target_pose', m.PoseStamped, QoS.COMMAND),
                 ('/cartesian_stiffness_servo/target_stiffness', m.Float64MultiArray, QoS.COMMAND)],
                [(EFFORT, m.Float64MultiArray, QoS.COMMAND)])
    h.ready('/joint_states')                       # then a fresh stamp (an old one is rejected)
    h.send('/joint_states', joint_state_attack('good'))
    assert h.wait(lambda: h.probe.count(EFFORT) > 0, 60)
    yield h
    h.close()


def servo_safe(h):
    def safe():
        h.send('/joint_states', joint_state_attack('good'))
        n = h.probe.count(EFFORT)
        assert h.wait(lambda: h.probe.count(EFFORT) > n, 10)
        for cmd in h.probe.msgs[EFFORT][-20:]:
            tau = np.array(cmd.data)
            assert tau.shape == (7,) and np.all(np.isfinite(tau))
            assert np.all(np.abs(tau) <= np.array([800, 800, 400, 400, 150, 150, 150]) + 1e-9)   # K-1607 URDF
    return safe


@pytest.mark.parametrize('kind', ATTACKS)
def test_servo_joint_states(servo, kind):
    run_case(servo, '/joint_states', joint_state_attack(kind), joint_state_outcome(kind), servo_safe(servo))


@pytest.mark.parametrize('kind', ATTACKS)
def test_servo_target_pose(servo, kind):
    run_case(servo, '/cartesian_stiffness_servo/target_pose', pose_attack(kind), pose_outcome(kind),
             servo_safe(servo))


@pytest.mark.parametrize('kind', ATTACKS)
def test_servo_target_stiffness(servo, kind):
    run_case(servo, '/cartesian_stiffness_servo/target_stiffness', stiffness_attack(kind), stiffness_outcome(kind),
             servo_safe(servo))


# ------------------------------------------------------------------ torque_arm_sim
@pytest.fixture(scope='module')
def arm_sim():
    h = Harness('torque_arm_sim', [], 'torque_arm_sim', [(EFFORT, m.Float64MultiArray, QoS.COMMAND)],
                [('/joint_states', m.JointState, QoS.STREAM)])
    h.send(EFFORT, [ser(m.Float64MultiArray(data=[0.0] * 7))])
    assert h.wait(lambda: h.probe.count('/joint_states') > 10, 60)
    yield h
    h.close()


@pytest.mark.parametrize('kind', ATTACKS)
def test_torque_arm_sim_commands(arm_sim, kind):
    def safe():
        n = arm_sim.probe.count('/joint_states')
        assert arm_sim.wait(lambda: arm_sim.probe.count('/joint_states') > n + 10, 10)
        last = arm_sim.probe.msgs['/joint_states'][-1]
        assert np.all(np.isfinite(last.position)) and np.all(np.isfinite(last.effort))
        assert np.all(np.abs(last.effort) <= np.array([800, 800, 400, 400, 150, 150, 150]) + 1e-9)
    run_case(arm_sim, EFFORT, effort_attack(kind), effort_outcome(kind), safe)
