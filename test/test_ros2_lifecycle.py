"""``ros2 lifecycle`` (real ros2cli on rmw_cyclonedds_cpp) against our managed nodes, on both backends.

cartesian_stiffness_servo (with torque_arm_sim) and module_bridge run as separate processes with
``autostart:=false``; ``ros2 lifecycle nodes / get / list / set`` drive them through every
primary state while a dds probe records the servo's torque commands and the
``~/transition_event`` topic. Every CLI call fails on any rmw warning in its stderr. A real
rclpy ``LifecycleNode`` is the reference for the state and transition tables and the endpoint
types, and the lifecycle_msgs mirrors are compared with ``ros2 interface show`` and with the
installed type hashes.
"""

import json
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from proc_util import stop
from ros2_util import RCLPY_MISSING, requires_ros2, ros2, ros2_env
from test_ros2_cli import assert_no_rmw_warnings

pytestmark = [requires_ros2, pytest.mark.integration, pytest.mark.slow]

LIFECYCLE_TYPES = ('lifecycle_msgs/msg/State', 'lifecycle_msgs/msg/Transition',
                   'lifecycle_msgs/msg/TransitionDescription', 'lifecycle_msgs/msg/TransitionEvent')
LIFECYCLE_SERVICES = ('lifecycle_msgs/srv/ChangeState', 'lifecycle_msgs/srv/GetState',
                      'lifecycle_msgs/srv/GetAvailableStates', 'lifecycle_msgs/srv/GetAvailableTransitions')


def _ros_share(package: str) -> Path:
    res = subprocess.run([sys.executable, '-c', f'from ament_index_python.packages import get_package_share_directory '
                          f'as g; print(g("{package}"))'], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr[-1000:]
    return Path(res.stdout.strip())


def test_lifecycle_mirrors_have_the_installed_type_hashes_and_texts():
    from vsa_cubebot_control.transport import messages as m
    from vsa_cubebot_control.transport import services
    share = _ros_share('lifecycle_msgs')
    for ros_type in LIFECYCLE_TYPES + LIFECYCLE_SERVICES:
        kind, name = ros_type.split('/')[1:]
        hashes = {h['type_name']: h['hash_string']
                  for h in json.loads((share / kind / f'{name}.json').read_text())['type_hashes']}
        if kind == 'msg':
            assert m.type_hash(ros_type) == hashes[ros_type], ros_type
        else:
            assert services.service_type(ros_type).type_hash() == hashes[ros_type], ros_type
            for part in ('Request', 'Response', 'Event'):
                assert m.type_hash(f'{ros_type}_{part}') == hashes[f'{ros_type}_{part}'], (ros_type, part)
    # the service texts as `ros2 interface show` prints them (no comments): request --- response
    for ros_type in LIFECYCLE_SERVICES:
        shown = ros2('interface', 'show', '--no-comments', ros_type, domain=0).stdout
        top = [line.split('#', 1)[0].strip() for line in shown.splitlines() if not line.startswith('\t')]
        top = [line for line in top if line]
        request, response = ' '.join(top).split('---')
        ours = [m.definition(f'{ros_type}_{part}').replace('lifecycle_msgs/', '').strip()
                for part in ('Request', 'Response')]
        assert request.strip() == ours[0].replace('\n', ' ') and response.strip() == ours[1].replace('\n', ' '), \
            (ros_type, shown)


RCLPY_REFERENCE = '''
import json, rclpy
from rclpy.lifecycle import LifecycleNode
rclpy.init()
node = LifecycleNode('reference')
sm = node._state_machine
per_state = {}
for label in ('configure', 'activate'):
    per_state[sm.current_state[1]] = [list(t) for t in sm.available_transitions]
    getattr(node, 'trigger_' + label)()
per_state[sm.current_state[1]] = [list(t) for t in sm.available_transitions]
print(json.dumps({'states': [list(s) for s in sm.available_states], 'graph': [list(t) for t in sm.transition_graph],
                  'per_state': per_state}))
'''


@pytest.mark.skipif(bool(RCLPY_MISSING), reason=RCLPY_MISSING or 'rclpy')
def test_state_machine_tables_equal_rclpy_lifecycle_node():
    from vsa_cubebot_control.transport import lifecycle as lc
    res = subprocess.run([sys.executable, '-c', RCLPY_REFERENCE], capture_output=True, text=True, timeout=120,
                         env=ros2_env(random.SystemRandom().randint(1, 200)))
    assert res.returncode == 0, res.stderr[-2000:]
    ref = json.loads(res.stdout.strip().splitlines()[-1])
    assert ref['states'] == [[k, v] for k, v in lc.STATE_LABELS.items()]

    def row(e):
        return [e.id, e.label, e.start, lc.STATE_LABELS[e.start], e.goal, lc.STATE_LABELS[e.goal]]
    assert ref['graph'] == [row(e) for e in lc.TRANSITIONS]
    machine = lc.LifecycleStateMachine()
    for label in ('configure', 'activate', None):
        assert ref['per_state'][machine.label] == [row(e) for e in machine.available_transitions()]
        if label:
            machine.trigger(label=label)


class Managed:
    """torque_arm_sim + cartesian_stiffness_servo + module_bridge (autostart off) on one backend."""

    def __init__(self, backend: str):
        from vsa_cubebot_control.transport import QoS, create_transport
        from vsa_cubebot_control.transport.messages import DiagnosticArray, Float64MultiArray, TransitionEvent
        self.backend = backend
        self.domain = random.SystemRandom().randint(1, 200)
        env = ros2_env(self.domain)
        self.procs = {}
        # the sim brakes until the first command; a generous command timeout keeps a loaded machine's
        # hiccups from dropping the arm between commands; joint states and commands at 200 Hz (the
        # lifecycle does not depend on the rate) leave the CLI some CPU on 2 shared cores
        for name, extra in (('torque_arm_sim', ['-p', 'command_timeout:=2.0', '-p', 'publish_rate_hz:=200.0']),
                            ('cartesian_stiffness_servo', ['-p', 'autostart:=false', '-p', 'trigger:=timer',
                                                           '-p', 'rate_hz:=200.0']),
                            ('module_bridge', ['-p', 'autostart:=false'])):
            args = [sys.executable, '-m', f'vsa_cubebot_control.nodes.{name}', '--transport', backend]
            self.procs[name] = subprocess.Popen(args + (['--ros-args', *extra] if extra else []), env=env,
                                                stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                                stdin=subprocess.DEVNULL, text=True)
        self.probe = create_transport('lifecycle_probe', backend='dds', domain_id=self.domain)
        self.commands, self.events = [], []
        self.probe.create_subscription(Float64MultiArray, '/effort_controller/commands',
                                       lambda m: self.commands.append((time.monotonic(), np.array(m.data))),
                                       QoS('reliable', 'volatile', 'keep_last', 1000))
        self.probe.create_subscription(TransitionEvent, '/cartesian_stiffness_servo/transition_event',
                                       self.events.append, QoS.STREAM)
        self.servo_diag = {}
        self.probe.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, QoS.STREAM)

    def _on_diag(self, msg):
        for status in msg.status:
            if status.name == 'cartesian_stiffness_servo':
                self.servo_diag = {kv.key: kv.value for kv in status.values}

    def cli(self, *args, timeout=120.0):
        res = ros2(*args, domain=self.domain, timeout=timeout, check=False)
        assert_no_rmw_warnings(res.stderr, 'ros2 ' + ' '.join(args))
        return res

    def set(self, node, label, expected):
        """``ros2 lifecycle set NODE LABEL``, then the state must be ``expected``. rmw_cyclonedds drops a
        reply when the client's reply reader has not matched within 100 ms (rmw_send_response) and
        ros2cli then waits for ever: on a loaded machine that happens to the rclpy node's replies, so a
        call that times out counts if the node did take the transition (``ros2 lifecycle get``)."""
        try:
            res = self.cli('lifecycle', 'set', node, label, '--no-daemon', timeout=60.0)
            assert 'Transitioning successful' in res.stdout, (node, label, res.stdout, res.stderr)
        except subprocess.TimeoutExpired:
            print(f'{self.backend}: ros2 lifecycle set {node} {label}: no reply within 60 s, checking the state')
        assert self.cli('lifecycle', 'get', node, '--no-daemon').stdout.strip() == expected, (node, label)

    def spin(self, seconds):
        self.probe.spin_until(lambda: False, seconds)

    def commands_since(self, t0):
        return [c for t, c in self.commands if t >= t0]

    def close(self):
        self.probe.shutdown()
        return {name: stop(p, signal.SIGINT, timeout=20) for name, p in self.procs.items()}


@pytest.fixture(scope='module', params=['dds', 'ros'])
def managed(request):
    if request.param == 'ros' and RCLPY_MISSING:
        pytest.skip(RCLPY_MISSING)
    g = Managed(request.param)
    try:
        deadline = time.monotonic() + 90
        nodes = ''
        while time.monotonic() < deadline:
            for name, proc in g.procs.items():
                if proc.poll() is not None:
                    raise AssertionError(f'{name} ({g.backend}) exited {proc.returncode}: {proc.stderr.read()[-2000:]}')
            nodes = g.cli('lifecycle', 'nodes', '--no-daemon').stdout
            if {'/cartesian_stiffness_servo', '/module_bridge'} <= set(nodes.split()):
                break
        yield g, nodes
    finally:
        outputs = g.close()
    for name, (code, _out, err) in outputs.items():
        assert code == 0, f'{name} ({g.backend}) exited {code} on SIGINT: {err[-1500:]}'


def test_ros2_lifecycle_nodes_lists_the_managed_nodes_only(managed):
    g, nodes = managed
    assert set(nodes.split()) == {'/cartesian_stiffness_servo', '/module_bridge'}, nodes   # not torque_arm_sim
    services = g.cli('service', 'list', '-t', '--no-daemon').stdout
    for name, kind in (('change_state', 'ChangeState'), ('get_state', 'GetState'),
                       ('get_available_states', 'GetAvailableStates'),
                       ('get_available_transitions', 'GetAvailableTransitions'),
                       ('get_transition_graph', 'GetAvailableTransitions')):
        for node in ('cartesian_stiffness_servo', 'module_bridge'):
            assert f'/{node}/{name} [lifecycle_msgs/srv/{kind}]' in services, (node, name, services)


def test_ros2_lifecycle_set_get_list_drive_the_servo_through_its_states(managed):
    g, _ = managed

    def held_by_gravity_and_damping():
        # inactive; or, on a loaded machine, a joint state late by more than stale_timeout: the fallback,
        # the same gravity + damping torque
        return g.servo_diag.get('lifecycle') == 'inactive' and g.servo_diag.get('mode') in ('inactive', 'fallback')
    servo = '/cartesian_stiffness_servo'
    assert g.cli('lifecycle', 'get', servo, '--no-daemon').stdout.strip() == 'unconfigured [1]'
    t0 = time.monotonic()
    g.spin(1.0)
    assert g.commands_since(t0) == [], 'an unconfigured servo sent torque commands'
    listed = g.cli('lifecycle', 'list', servo, '--no-daemon').stdout
    assert '- configure [1]\n\tStart: unconfigured\n\tGoal: configuring' in listed and '- shutdown [5]' in listed, listed
    g.set(servo, 'configure', 'inactive [2]')
    t1 = time.monotonic()
    g.spin(1.0)
    held = g.commands_since(t1)
    assert len(held) > 20, f'inactive: {len(held)} commands in 1 s'
    # the exact hold torque (gravity + damping) is checked cycle by cycle in test_lifecycle_nodes; here:
    # it carries the arm (a large, finite torque)
    assert np.abs(np.array(held)).max() > 50.0 and np.all(np.isfinite(held))
    assert g.probe.spin_until(held_by_gravity_and_damping, 10), g.servo_diag
    g.set(servo, 'activate', 'active [3]')
    assert g.probe.spin_until(lambda: g.servo_diag.get('mode') == 'servo'
                              and g.servo_diag.get('stiffness_scale') == '1.000', 10), g.servo_diag
    around = np.array([c for t, c in g.commands if t >= t1])
    steps = np.abs(np.diff(around, axis=0)).max(axis=1)
    print(f'{g.backend}: largest torque change between two commands across activate: {steps.max():.3f} Nm')
    from vsa_cubebot_control.arm_setup import load_arm
    assert np.all(np.isfinite(around)) and np.all(np.abs(around) <= load_arm('k1607').robot.effort_limit + 1e-9)
    # a second activate is refused with the transitions that are available
    again = g.cli('lifecycle', 'set', servo, 'activate', '--no-daemon')
    assert 'Unknown transition requested' in again.stdout + again.stderr and '- deactivate [4]' in again.stdout + again.stderr
    g.set(servo, 'deactivate', 'inactive [2]')
    assert g.probe.spin_until(held_by_gravity_and_damping, 10), g.servo_diag
    g.set(servo, 'cleanup', 'unconfigured [1]')
    t2 = time.monotonic()
    g.spin(0.5)
    late = [c for t, c in g.commands if t >= t2 + 0.2]
    assert late == [], 'commands after cleanup'
    g.spin(0.5)
    states = [(e.start_state.label, e.goal_state.label) for e in g.events]
    assert states == [('unconfigured', 'configuring'), ('configuring', 'inactive'), ('inactive', 'activating'),
                      ('activating', 'active'), ('active', 'deactivating'), ('deactivating', 'inactive'),
                      ('inactive', 'cleaningup'), ('cleaningup', 'unconfigured')], states
    assert [e.transition.label for e in g.events][::2] == ['configure', 'activate', 'deactivate', 'cleanup']


def test_ros2_lifecycle_set_drives_the_bridge(managed):
    g, _ = managed
    bridge = '/module_bridge'
    for label, state in (('configure', 'inactive [2]'), ('activate', 'active [3]'), ('deactivate', 'inactive [2]'),
                         ('shutdown', 'finalized [4]')):
        g.set(bridge, label, state)
    assert g.cli('lifecycle', 'list', bridge, '--no-daemon').stdout.strip() == ''     # finalized: nothing left
