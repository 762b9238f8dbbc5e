"""``ros2 lifecycle`` (real ros2cli on rmw_cyclonedds_cpp) against our managed nodes, on both backends.

cartesian_stiffness_servo and module_bridge run as separate processes with ``autostart:=false``
on the backend under test (the servo's joint states come from this process: the K-1607 at rest,
as torque_arm_sim's braked start gave them; no physics is tested here, and a sim process per
graph, its 1 kHz physics timer, took a fifth of a core on dds and half a core on rclpy);
``ros2 lifecycle nodes / get / list / set`` drive them through every primary state while dds
probes record the servo's torque commands and both nodes' ``~/transition_event`` topics. Both
backends' graphs, and the servo's and the bridge's transitions, run side by side (each CLI call
mostly waits for discovery); the tests check what each run saw. The calls go through each
domain's ros2 daemon, as a user's do. Every CLI call fails on any rmw warning in its stderr, each
daemon on any in its output, and on outliving ``ros2 daemon stop`` at the end. A real rclpy
``LifecycleNode`` is the reference for the state and transition tables and the endpoint types,
and the lifecycle_msgs mirrors are compared with ``ros2 interface show`` and with the installed
type hashes.
"""

import json
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from ros2_util import (RCLPY_MISSING, NodeGroup, Ros2Call, Ros2Daemon, fresh_daemon_domain, fresh_domain, requires_ros2,
                       ros2_env, stop_daemon)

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
    # the service texts as `ros2 interface show` prints them (no comments): request --- response; the
    # four calls side by side (each one mostly starts ros2)
    shown_by = {t: Ros2Call('interface', 'show', '--no-comments', t, domain=0) for t in LIFECYCLE_SERVICES}
    for ros_type in LIFECYCLE_SERVICES:
        shown = shown_by[ros_type].result(timeout=120).stdout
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
                         env=ros2_env(fresh_domain()))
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


SERVO, BRIDGE = '/cartesian_stiffness_servo', '/module_bridge'
#: a ``ros2 lifecycle set`` whose node took the transition gets this long for its reply afterwards:
#: rmw_cyclonedds drops a reply when the client's reply reader has not matched within 100 ms
#: (rmw_send_response), and ros2cli then waits for ever; on a loaded machine that happens to the
#: rclpy node's replies. The transition itself is then shown by the node's transition_event.
REPLY_GRACE_S = 15.0
#: ... and one with no transition at all within this long is tried once more (a lost reply to its
#: get_available_transitions request, which comes first)
NO_TRANSITION_S = 60.0


def managed_nodes() -> dict:
    # a 0.5 s stale timeout keeps a loaded machine's hiccups from making the servo refuse activate
    # ("the last joint state arrived ... ago"); joint states and commands at 100 Hz, the bridge's
    # commands at 20 Hz (the lifecycle does not depend on the rates) leave the CLI calls CPU on 2 shared cores
    return {'cartesian_stiffness_servo': ['--ros-args', '-p', 'autostart:=false', '-p', 'trigger:=timer',
                                          '-p', 'rate_hz:=100.0', '-p', 'stale_timeout:=0.5'],
            'module_bridge': ['--ros-args', '-p', 'autostart:=false', '-p', 'rate_hz:=20.0']}


class JointStateFeed:
    """``/joint_states`` at 100 Hz (stream QoS, stamped with wall time) from a thread of this process:
    the K-1607 at rest in torque_arm_sim's start configuration ('figure3'), as the braked sim sent them."""

    def __init__(self, domain: int) -> None:
        from vsa_cubebot_control.arm_setup import load_arm
        from vsa_cubebot_control.transport import QoS, create_transport
        from vsa_cubebot_control.transport.messages import Header, JointState, Time
        arm = load_arm('k1607')
        q = [float(v) for v in arm.configurations['figure3']]
        self._msg = lambda ns: JointState(header=Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)),
                                          name=list(arm.robot.joint_names), position=q, velocity=[0.0] * len(q),
                                          effort=[0.0] * len(q))
        self.t = create_transport('joint_state_feed', backend='dds', domain_id=domain)
        self._pub = self.t.create_publisher(JointState, '/joint_states', QoS.STREAM)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            self._pub.publish(self._msg(time.time_ns()))
            next_t = max(next_t + 0.01, time.monotonic() - 0.1)   # 100 Hz; after a stall no burst
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(10)
        self.t.shutdown()


class Probe:
    """A dds node on the graph's domain: one node's transition events (and, for the servo, its torque
    commands and diagnostics), spun while that node's CLI calls run."""

    def __init__(self, domain: int, node: str) -> None:
        from vsa_cubebot_control.transport import QoS, create_transport
        from vsa_cubebot_control.transport.messages import DiagnosticArray, Float64MultiArray, TransitionEvent
        self.t = create_transport(f'lifecycle_probe_{node.strip("/")}', backend='dds', domain_id=domain)
        self.events, self.commands, self.servo_diag = [], [], {}
        self.t.create_subscription(TransitionEvent, f'{node}/transition_event', self.events.append, QoS.STREAM)
        if node == SERVO:
            self.t.create_subscription(Float64MultiArray, '/effort_controller/commands',
                                       lambda m: self.commands.append((time.monotonic(), np.array(m.data))),
                                       QoS('reliable', 'volatile', 'keep_last', 1000))
            self.t.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, QoS.STREAM)

    def _on_diag(self, msg):
        for status in msg.status:
            if status.name == 'cartesian_stiffness_servo':
                self.servo_diag = {kv.key: kv.value for kv in status.values}

    def spin(self, seconds):
        self.t.spin_until(lambda: False, seconds)

    def commands_since(self, t0):
        return [c for t, c in self.commands if t >= t0]


class Managed:
    """cartesian_stiffness_servo + module_bridge (autostart off) on one backend, the servo's joint
    states, a probe per managed node, and the ros2 CLI on their domain."""

    def __init__(self, backend: str):
        self.backend = backend
        self.nodes = NodeGroup(backend, managed_nodes(), domain=fresh_daemon_domain())
        self.domain = self.nodes.domain
        self.daemon = None   # the domain's ros2 daemon: wait_listed starts it
        self.probes = {node: Probe(self.domain, node) for node in (SERVO, BRIDGE)}
        self.feed = JointStateFeed(self.domain)
        self.lost_replies = []

    def calls(self, probe, *calls, timeout=120.0):
        """CLI calls side by side, ``probe`` spun meanwhile; their CompletedProcesses (rmw warnings checked)."""
        started = [Ros2Call(*args, domain=self.domain) for args in calls]
        deadline = time.monotonic() + timeout
        while not all(c.done() for c in started) and time.monotonic() < deadline:
            self.nodes.check_alive()
            probe.t.spin_once(0.05)
        return [c.result(timeout=1.0, check=False) for c in started]

    def set(self, node, label, goal):
        """``ros2 lifecycle set NODE LABEL``: it prints ``Transitioning successful`` and the node's
        transition_event says it reached ``goal``; or (REPLY_GRACE_S) the reply was lost after the node
        took the transition, which the event shows; the call is tried again only when no transition
        came at all."""
        probe = self.probes[node]
        for _attempt in range(2):
            n = len(probe.events)

            def reached():
                return any(e.goal_state.label == goal for e in probe.events[n:])
            call = Ros2Call('lifecycle', 'set', node, label, domain=self.domain)
            t0, t_reached = time.monotonic(), None
            while not call.done():
                self.nodes.check_alive()
                probe.t.spin_once(0.05)
                now = time.monotonic()
                if t_reached is None and reached():
                    t_reached = now
                if (t_reached is not None and now > t_reached + REPLY_GRACE_S) or \
                        (t_reached is None and now > t0 + NO_TRANSITION_S):
                    break
            if call.done():
                res = call.result(check=False)
                assert 'Transitioning successful' in res.stdout, (node, label, res.stdout, res.stderr)
                assert probe.t.spin_until(reached, 10), (node, label, 'no transition event to', goal)
                return
            call.kill()
            if t_reached is not None:
                self.lost_replies.append((node, label))
                print(f'{self.backend}: ros2 lifecycle set {node} {label}: no reply {REPLY_GRACE_S:.0f} s after the '
                      f'node reached {goal} (rmw_cyclonedds dropped it)')
                return
            print(f'{self.backend}: ros2 lifecycle set {node} {label}: no transition in {NO_TRANSITION_S:.0f} s, again')
        raise AssertionError(f'{self.backend}: ros2 lifecycle set {node} {label} never reached {goal}')

    def close(self):
        """Stop the feed, the probes, the nodes, then the daemon: (the nodes' outputs, the daemon's failure or None)."""
        self.feed.close()
        for probe in self.probes.values():
            probe.t.shutdown()
        outputs = self.nodes.close()
        return outputs, stop_daemon(self.daemon, self.domain)


def wait_listed(g: Managed) -> str:
    """Start the domain's ros2 daemon; until the probes see both managed nodes' transition_event
    publishers (in process: no CLI start-up per try), then ``ros2 lifecycle nodes`` (through the
    daemon, as every call here) until it lists both; its last output."""
    g.daemon = Ros2Daemon(g.domain)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not all(probe.t.get_publishers_qos(f'{node}/transition_event')
                                                  for node, probe in g.probes.items()):
        g.nodes.check_alive()
        g.probes[SERVO].t.spin_once(0.1)
    deadline = time.monotonic() + 120
    nodes = ''
    while time.monotonic() < deadline:
        (res,) = g.calls(g.probes[SERVO], ('lifecycle', 'nodes'))
        nodes = res.stdout
        if {SERVO, BRIDGE} <= set(nodes.split()):
            break
    return nodes


def drive_servo(g: Managed, ready) -> dict:
    """The servo through configure, activate, (a refused second activate), deactivate and cleanup,
    checking its torque commands around each transition; returns what the checks of the nodes test need."""
    ready.result()
    p = g.probes[SERVO]

    def held_by_gravity_and_damping():
        # inactive; or, on a loaded machine, a joint state late by more than stale_timeout: the fallback,
        # the same gravity + damping torque
        return p.servo_diag.get('lifecycle') == 'inactive' and p.servo_diag.get('mode') in ('inactive', 'fallback')
    # the probe matched the servo's command publisher: from here on, a command sent would be seen
    assert p.t.spin_until(lambda: p.t.get_publishers_qos('/effort_controller/commands'), 60), 'servo publisher unseen'
    t_unconfigured = time.monotonic()
    got, listed, services = g.calls(p, ('lifecycle', 'get', SERVO),
                                    ('lifecycle', 'list', SERVO), ('service', 'list', '-t'))
    assert got.stdout.strip() == 'unconfigured [1]', got.stdout + got.stderr
    assert '- configure [1]\n\tStart: unconfigured\n\tGoal: configuring' in listed.stdout and \
        '- shutdown [5]' in listed.stdout, listed.stdout + listed.stderr
    p.spin(max(0.0, t_unconfigured + 1.0 - time.monotonic()))
    assert p.commands == [], f'an unconfigured servo sent torque commands ({time.monotonic() - t_unconfigured:.1f} s)'
    g.set(SERVO, 'configure', 'inactive')
    t1 = time.monotonic()
    p.spin(1.0)
    held = p.commands_since(t1)
    assert len(held) > 20, f'inactive: {len(held)} commands in 1 s'
    # the exact hold torque (gravity + damping) is checked cycle by cycle in test_lifecycle_nodes; here:
    # it carries the arm (a large, finite torque)
    assert np.abs(np.array(held)).max() > 50.0 and np.all(np.isfinite(held))
    assert p.t.spin_until(held_by_gravity_and_damping, 10), p.servo_diag
    g.set(SERVO, 'activate', 'active')
    assert p.t.spin_until(lambda: p.servo_diag.get('mode') == 'servo'
                          and p.servo_diag.get('stiffness_scale') == '1.000', 10), p.servo_diag
    around = np.array(p.commands_since(t1))
    steps = np.abs(np.diff(around, axis=0)).max(axis=1)
    print(f'{g.backend}: largest torque change between two commands across activate: {steps.max():.3f} Nm')
    from vsa_cubebot_control.arm_setup import load_arm
    assert np.all(np.isfinite(around)) and np.all(np.abs(around) <= load_arm('k1607').robot.effort_limit + 1e-9)
    # active, as ros2 lifecycle get says, and a second activate is refused with the transitions available
    got, again = g.calls(p, ('lifecycle', 'get', SERVO), ('lifecycle', 'set', SERVO, 'activate'))
    assert got.stdout.strip() == 'active [3]', got.stdout + got.stderr
    assert 'Unknown transition requested' in again.stdout + again.stderr and \
        '- deactivate [4]' in again.stdout + again.stderr, again.stdout + again.stderr
    g.set(SERVO, 'deactivate', 'inactive')
    assert p.t.spin_until(held_by_gravity_and_damping, 10), p.servo_diag
    g.set(SERVO, 'cleanup', 'unconfigured')
    t2 = time.monotonic()
    p.spin(1.0)
    late = [c for t, c in p.commands if t >= t2 + 0.2]
    assert late == [], 'commands after cleanup'
    states = [(e.start_state.label, e.goal_state.label) for e in p.events]
    assert states == [('unconfigured', 'configuring'), ('configuring', 'inactive'), ('inactive', 'activating'),
                      ('activating', 'active'), ('active', 'deactivating'), ('deactivating', 'inactive'),
                      ('inactive', 'cleaningup'), ('cleaningup', 'unconfigured')], states
    assert [e.transition.label for e in p.events][::2] == ['configure', 'activate', 'deactivate', 'cleanup']
    return {'services': services.stdout}


def drive_bridge(g: Managed, ready) -> None:
    """The bridge through configure, activate, deactivate and shutdown; then finalized, with no transition left."""
    ready.result()
    p = g.probes[BRIDGE]
    for label, goal in (('configure', 'inactive'), ('activate', 'active'), ('deactivate', 'inactive'),
                        ('shutdown', 'finalized')):
        g.set(BRIDGE, label, goal)
    got, listed = g.calls(p, ('lifecycle', 'get', BRIDGE), ('lifecycle', 'list', BRIDGE))
    assert got.stdout.strip() == 'finalized [4]', got.stdout + got.stderr
    assert listed.returncode == 0 and listed.stdout.strip() == '', listed.stdout + listed.stderr  # nothing left
    assert [e.transition.label for e in p.events][::2] == ['configure', 'activate', 'deactivate', 'shutdown']
    assert [e.goal_state.label for e in p.events][1::2] == ['inactive', 'active', 'inactive', 'finalized']


@pytest.fixture(scope='module')
def runs():
    """Both backends' graphs side by side, each driven through its transitions (servo and bridge side
    by side); {(backend, 'nodes' | 'servo' | 'bridge'): future}. Every node must exit 0 on SIGINT at the end."""
    backends = ['dds'] + ([] if RCLPY_MISSING else ['ros'])
    graphs = {b: Managed(b) for b in backends}
    futures = {}
    try:
        with ThreadPoolExecutor(3 * len(graphs)) as pool:
            for b, g in graphs.items():
                futures[(b, 'nodes')] = ready = pool.submit(wait_listed, g)
                futures[(b, 'servo')] = pool.submit(drive_servo, g, ready)
                futures[(b, 'bridge')] = pool.submit(drive_bridge, g, ready)
        for b, g in graphs.items():
            if g.lost_replies:
                print(f'{b}: replies lost after the transition (shown by its event): {g.lost_replies}')
        yield futures
    finally:
        with ThreadPoolExecutor(len(graphs)) as pool:
            outputs = dict(zip(graphs, pool.map(Managed.close, graphs.values())))
    for b, (out, _daemon_failed) in outputs.items():
        graphs[b].nodes.assert_clean(out)
    for b, (_out, daemon_failed) in outputs.items():
        if daemon_failed is not None:
            raise AssertionError(f'{b}: {daemon_failed}') from daemon_failed


@pytest.fixture(params=['dds', 'ros'])
def backend(request):
    if request.param == 'ros' and RCLPY_MISSING:
        pytest.skip(RCLPY_MISSING)
    return request.param


def test_ros2_lifecycle_nodes_lists_the_managed_nodes_only(runs, backend):
    nodes = runs[(backend, 'nodes')].result()
    assert set(nodes.split()) == {SERVO, BRIDGE}, nodes   # not the probes and the feed (unmanaged dds nodes)
    services = runs[(backend, 'servo')].result()['services']
    for name, kind in (('change_state', 'ChangeState'), ('get_state', 'GetState'),
                       ('get_available_states', 'GetAvailableStates'),
                       ('get_available_transitions', 'GetAvailableTransitions'),
                       ('get_transition_graph', 'GetAvailableTransitions')):
        for node in (SERVO, BRIDGE):
            assert f'{node}/{name} [lifecycle_msgs/srv/{kind}]' in services, (node, name, services)


def test_ros2_lifecycle_set_get_list_drive_the_servo_through_its_states(runs, backend):
    runs[(backend, 'servo')].result()     # drive_servo's checks, raised here


def test_ros2_lifecycle_set_drives_the_bridge(runs, backend):
    runs[(backend, 'bridge')].result()    # drive_bridge's checks, raised here
