"""The real ROS 2 command line (ros2cli on rmw_cyclonedds_cpp) against our nodes, on both backends.

One graph per backend (module-scoped: trajectory_planner, torque_arm_sim and
cartesian_stiffness_servo as separate processes on one random domain), then the CLI calls users
make: ``ros2 node list``, ``ros2 topic list -t / echo --once / hz / pub``, ``ros2 service list``,
``ros2 param list / get / set / describe``. Every call also FAILS on any rmw_cyclonedds warning in
its stderr (``Failed to parse type hash ... from USER_DATA '(null)'`` was printed once per service
endpoint of a dds node before the endpoints carried rmw's USER_DATA).
"""

import json
import math
import random
import re
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import pytest
import yaml
from proc_util import REPO, stop
from ros2_util import RCLPY_MISSING, requires_ros2, ros2, ros2_env

pytestmark = [requires_ros2, pytest.mark.integration, pytest.mark.slow]

NODES = ('trajectory_planner', 'torque_arm_sim', 'cartesian_stiffness_servo')
PARAM_SERVICES = ('describe_parameters', 'get_parameter_types', 'get_parameters', 'list_parameters',
                  'set_parameters', 'set_parameters_atomically')
#: what rmw_cyclonedds (or rcl/rclpy) prints when something on the wire is off
RMW_COMPLAINT = re.compile(r'\[(WARN|ERROR)\][^\n]*\[rmw_cyclonedds_cpp\]|Failed to parse type hash|USER_DATA')


def assert_no_rmw_warnings(stderr: str, what: str) -> None:
    bad = [line for line in stderr.splitlines() if RMW_COMPLAINT.search(line)]
    assert not bad, f'{what}: rmw complained {len(bad)} time(s), first: {bad[0]}'


class Graph:
    """The three node processes of one backend and the ros2 CLI on their domain."""

    def __init__(self, backend: str) -> None:
        self.backend = backend
        self.domain = random.SystemRandom().randint(1, 200)
        self.prefetched = {}
        self.pool = None
        env = ros2_env(self.domain)
        self.procs = {}
        for name in NODES:
            args = [sys.executable, '-m', f'vsa_cubebot_control.nodes.{name}', '--transport', backend]
            if name == 'trajectory_planner':
                args += ['--params-file', str(REPO / 'config' / 'circle_drawing.yaml')]
            self.procs[name] = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                                stdin=subprocess.DEVNULL, text=True)

    def cli(self, *args, timeout: float = 60.0, check: bool = True) -> subprocess.CompletedProcess:
        future = self.prefetched.pop(tuple(map(str, args)), None)
        res = future.result() if future is not None else ros2(*args, domain=self.domain, timeout=timeout,
                                                              check=check)
        assert_no_rmw_warnings(res.stderr, 'ros2 ' + ' '.join(map(str, args)))
        return res

    def prefetch(self, calls) -> None:
        """Start CLI calls that change nothing side by side now (each ros2 call spends seconds in
        start-up and discovery); :meth:`cli` with the same arguments returns their result."""
        self.pool = ThreadPoolExecutor(4)
        for args in calls:
            self.prefetched[tuple(args)] = self.pool.submit(ros2, *args, domain=self.domain, timeout=120)

    def node_names(self) -> set:
        return set(self.cli('node', 'list', '--no-daemon', '--all').stdout.split())

    def close(self) -> dict:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
        outputs = {}
        for name, proc in self.procs.items():
            outputs[name] = stop(proc, signal.SIGINT, timeout=20)
        return outputs


@pytest.fixture(scope='module', params=['dds', 'ros'])
def graph(request):
    if request.param == 'ros' and RCLPY_MISSING:
        pytest.skip(RCLPY_MISSING)
    g = Graph(request.param)
    try:
        deadline = time.monotonic() + 60
        names = set()
        while time.monotonic() < deadline:
            for name, proc in g.procs.items():
                if proc.poll() is not None:
                    raise AssertionError(f'{name} ({g.backend}) exited {proc.returncode}: {proc.stderr.read()[-2000:]}')
            names = g.node_names()
            if all('/' + n in names for n in NODES):
                break
        assert all('/' + n in names for n in NODES), f'ros2 node list saw {sorted(names)}'
        g.prefetch(READ_ONLY_CALLS)
        yield g
    finally:
        outputs = g.close()
    for name, (code, _out, err) in outputs.items():
        assert code == 0, f'{name} ({g.backend}) exited {code} on SIGINT: {err[-1500:]}'


#: the calls of the tests below that change nothing (rejected parameter sets included)
READ_ONLY_CALLS = [
    ('topic', 'list', '-t', '--no-daemon'),
    ('service', 'list', '-t', '--no-daemon'),
    ('topic', 'echo', '/joint_states', '--once', '--no-daemon', '--full-length'),
    ('param', 'list', '/cartesian_stiffness_servo', '--no-daemon'),
    ('param', 'get', '/cartesian_stiffness_servo', 'joints', '--no-daemon'),
    ('param', 'describe', '/cartesian_stiffness_servo', 'damping_ratio', 'arm', 'publish_divider', '--no-daemon'),
    ('param', 'describe', '/torque_arm_sim', 'physics_rate_hz', 'command_timeout', '--no-daemon'),
    ('param', 'set', '/trajectory_planner', 'circle.radius_mm', '2000.0', '--no-daemon'),
    ('param', 'set', '/cartesian_stiffness_servo', 'damping_ratio', 'soft', '--no-daemon'),
    ('param', 'set', '/cartesian_stiffness_servo', 'damping_ratio', '7.0', '--no-daemon'),
    ('param', 'set', '/cartesian_stiffness_servo', 'damping_ratio', '0.0', '--no-daemon'),
]


def parallel(*calls):
    """Run independent CLI calls side by side (each one waits for discovery on its own)."""
    with ThreadPoolExecutor(len(calls)) as pool:
        return [f.result() for f in [pool.submit(c) for c in calls]]


# ---------------------------------------------------------------- graph listings
def test_node_topic_and_service_lists(graph):
    topics, services = parallel(lambda: graph.cli('topic', 'list', '-t', '--no-daemon').stdout,
                                lambda: graph.cli('service', 'list', '-t', '--no-daemon').stdout)
    listed = dict(re.findall(r'^(\S+) \[([^\]]+)\]$', topics, re.M))
    for topic, type_ in {'/joint_states': 'sensor_msgs/msg/JointState',
                         '/effort_controller/commands': 'std_msgs/msg/Float64MultiArray',
                         '/cartesian_stiffness_servo/current_pose': 'geometry_msgs/msg/PoseStamped',
                         '/cartesian_stiffness_servo/target_pose': 'geometry_msgs/msg/PoseStamped',
                         '/circle/equilibrium_trajectory': 'trajectory_msgs/msg/JointTrajectory',
                         '/circle/desired_path': 'nav_msgs/msg/Path',
                         '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray'}.items():
        assert listed.get(topic) == type_, f'{topic}: ros2 topic list -t says {listed.get(topic)!r}\n{topics}'
    srv = dict(re.findall(r'^(\S+) \[([^\]]+)\]$', services, re.M))
    for node in NODES:
        for name in PARAM_SERVICES:
            kind = ''.join(p.capitalize() for p in name.split('_'))
            assert srv.get(f'/{node}/{name}') == f'rcl_interfaces/srv/{kind}', f'/{node}/{name} missing:\n{services}'


def test_topic_echo_joint_states_once(graph):
    out = graph.cli('topic', 'echo', '/joint_states', '--once', '--no-daemon', '--full-length', timeout=60).stdout
    msg = yaml.safe_load(out.split('\n---')[0])
    assert msg['name'] == [f'joint{i}' for i in range(1, 8)]
    assert len(msg['position']) == 7 and all(math.isfinite(v) for v in msg['position'])
    assert msg['header']['stamp']['sec'] > 1_600_000_000  # wall time of this run, not zero


def test_topic_hz_matches_a_probe_on_the_same_topic(graph):
    """``ros2 topic hz`` of the servo's pose stream vs. our own dds subscriber over the same seconds."""
    import threading
    from vsa_cubebot_control.transport import QoS, create_transport
    from vsa_cubebot_control.transport.messages import PoseStamped
    probe = create_transport('hz_probe', backend='dds', domain_id=graph.domain)
    stamps = []
    probe.create_subscription(PoseStamped, '/cartesian_stiffness_servo/current_pose',
                              lambda m: stamps.append(time.monotonic()), QoS.STREAM)
    hz = subprocess.Popen(['ros2', 'topic', 'hz', '/cartesian_stiffness_servo/current_pose', '--window', '100000'],
                          env=ros2_env(graph.domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(hz.stdout), daemon=True)
    reader.start()
    try:
        first = None
        deadline = time.monotonic() + 90   # hz starts slowly on a loaded machine; then 8 s of averaging
        while time.monotonic() < deadline and (first is None or time.monotonic() < first + 8.0):
            probe.spin_once(0.05)
            if first is None and any('average rate' in line for line in lines):
                first = time.monotonic()
    finally:
        hz.send_signal(signal.SIGINT)
        _, err = hz.communicate(timeout=20)
        reader.join(10)
        probe.shutdown()
    out = ''.join(lines)
    assert_no_rmw_warnings(err, 'ros2 topic hz')
    rates = [float(r) for r in re.findall(r'average rate: ([0-9.]+)', out)]
    assert rates, f'ros2 topic hz printed no rate:\n{out[-1000:]}\n{err[-1000:]}'
    # hz averages every sample since it subscribed: compare with our count over those ~9 s
    recent = [s for s in stamps if s > stamps[-1] - 9.0]
    ours = (len(recent) - 1) / (recent[-1] - recent[0])
    assert ours > 1, f'the servo published its pose at only {ours:.1f} Hz'
    assert 0.6 * ours < rates[-1] < 1.4 * ours, f'ros2 topic hz says {rates[-1]:.1f} Hz, our subscriber {ours:.1f} Hz'


RCLPY_GRAPH_QOS = '''
import json, sys, time
import rclpy
rclpy.init()
node = rclpy.create_node('qos_inspector')
topics = sys.argv[1:]
found = {}
end = time.monotonic() + 60
while time.monotonic() < end and len(found) < len(topics):
    rclpy.spin_once(node, timeout_sec=0.2)
    for t in topics:
        infos = node.get_publishers_info_by_topic(t)
        if infos:
            found[t] = [[i.node_name, i.topic_type, i.qos_profile.reliability.name, i.qos_profile.durability.name,
                         i.qos_profile.history.name, i.qos_profile.depth] for i in infos]
print(json.dumps(found))
'''


def test_real_rmw_sees_the_qos_and_types_our_msg_docs_promise(graph):
    """rclpy's graph API (rmw_cyclonedds) on every documented topic our three nodes publish: type,
    node and QoS exactly as the topic's msg_docs page states."""
    pages = {}
    for page in (REPO / 'msg_docs').glob('*.md'):
        text = page.read_text()
        topic = re.search(r'^# `([^`]+)`', text, re.M)
        qos = re.search(r'\*\*QoS:\*\* .*?: (RELIABLE|BEST_EFFORT), (VOLATILE|TRANSIENT_LOCAL), KEEP_LAST (\d+)', text)
        type_ = re.search(r'\*\*Type:\*\* `([^`]+)`', text)
        if topic and qos and type_:
            pages[topic.group(1)] = (type_.group(1), qos.group(1), qos.group(2), int(qos.group(3)))
    expected_publishers = {'/joint_states': 'torque_arm_sim', '/effort_controller/commands': 'cartesian_stiffness_servo',
                           '/cartesian_stiffness_servo/current_pose': 'cartesian_stiffness_servo',
                           '/cartesian_stiffness_servo/commanded_wrench': 'cartesian_stiffness_servo',
                           '/circle/equilibrium_trajectory': 'trajectory_planner',
                           '/circle/desired_path': 'trajectory_planner'}
    res = subprocess.run([sys.executable, '-c', RCLPY_GRAPH_QOS, *expected_publishers], capture_output=True,
                         text=True, timeout=120, env=ros2_env(graph.domain))
    assert res.returncode == 0, res.stderr[-2000:]
    assert_no_rmw_warnings(res.stderr, 'rclpy graph query')
    found = json.loads(res.stdout.strip().splitlines()[-1])
    for topic, node in expected_publishers.items():
        type_, reliability, durability, depth = pages[topic]
        if (reliability, durability) == ('RELIABLE', 'VOLATILE'):   # msg_docs/README: publishers keep >= 1000
            depth = max(depth, 1000)
        assert found.get(topic) == [[node, type_, reliability, durability, 'KEEP_LAST', depth]], (topic, found.get(topic))


# ---------------------------------------------------------------- parameters
def test_param_list_get_describe(graph):
    listed, got, described, sim = parallel(
        lambda: graph.cli('param', 'list', '/cartesian_stiffness_servo', '--no-daemon').stdout,
        lambda: graph.cli('param', 'get', '/cartesian_stiffness_servo', 'joints', '--no-daemon').stdout,
        lambda: graph.cli('param', 'describe', '/cartesian_stiffness_servo', 'damping_ratio', 'arm', 'publish_divider',
                          '--no-daemon').stdout,
        lambda: graph.cli('param', 'describe', '/torque_arm_sim', 'physics_rate_hz', 'command_timeout',
                          '--no-daemon').stdout)
    names = set(listed.split())
    assert {'algorithm', 'stiffness', 'damping_ratio', 'joints', 'use_sim_time'} <= names, listed
    # config/cartesian_stiffness_servo.yaml's default joint order, as a string array
    assert got.strip() == "String values are: ['joint1', 'joint2', 'joint3', 'joint4', 'joint5', 'joint6', 'joint7']", got
    assert re.search(r'Parameter name: damping_ratio\n\s+Type: double\n\s+Description: .*\(0, 5\]', described), described
    assert re.search(r'Parameter name: arm\n\s+Type: string\n(.*\n)*?\s+Read only: true', described), described
    # the ranges of servo/parameters.py as FloatingPointRange / IntegerRange
    assert re.search(r'Parameter name: damping_ratio\n(.*\n)*?\s+Min value: 0\.0\n\s+Max value: 5\.0\n', described), \
        described
    assert re.search(r'Parameter name: publish_divider\n\s+Type: integer\n(.*\n)*?\s+Min value: 1\n\s+Max value: 1000000\n',
                     described), described
    # torque_arm_sim's table: [1000, 20000] Hz, read-only; command_timeout (0, inf] s, the open end in the text
    assert re.search(r'Parameter name: physics_rate_hz\n(.*\n)*?\s+Read only: true\n(.*\n)*?\s+Min value: 1000\.0\n'
                     r'\s+Max value: 20000\.0\n', sim), sim
    assert re.search(r'Parameter name: command_timeout\n\s+Type: double\n\s+Description: .*\(s, in \(0, inf\]\)\n'
                     r'(.*\n)*?\s+Min value: 0\.0\n\s+Max value: inf\n', sim), sim


def test_param_set_rejections_show_our_reason_and_accepts_valid_values(graph):
    def set_(node, name, value):
        res = graph.cli('param', 'set', node, name, value, '--no-daemon')
        return (res.stdout + res.stderr).strip()  # ros2 param set prints a failure on stderr
    unreachable, wrong_type, out_of_range, open_end = parallel(
        lambda: set_('/trajectory_planner', 'circle.radius_mm', '2000.0'),
        lambda: set_('/cartesian_stiffness_servo', 'damping_ratio', 'soft'),
        lambda: set_('/cartesian_stiffness_servo', 'damping_ratio', '7.0'),
        lambda: set_('/cartesian_stiffness_servo', 'damping_ratio', '0.0'))
    # the planner refuses a circle it cannot reach and says why: the point and the reachable band
    assert unreachable.startswith('Setting parameter failed:'), unreachable
    assert re.search(r'distance from the shoulder [0-9.]+ mm, reachable \([0-9.]+, [0-9.]+\) mm', unreachable), \
        unreachable
    assert wrong_type.startswith('Setting parameter failed:'), wrong_type
    if graph.backend == 'dds':   # rclpy refuses a wrong type itself, before our callback, naming no parameter
        assert 'damping_ratio' in wrong_type, wrong_type
    else:
        assert 'Wrong parameter type' in wrong_type, wrong_type
    # outside the descriptor's FloatingPointRange (the table's): refused by the transport, naming the bounds
    assert out_of_range.startswith('Setting parameter failed:') and 'damping_ratio' in out_of_range, out_of_range
    if graph.backend == 'dds':
        assert '7.0 outside 0..5' in out_of_range, out_of_range
    else:   # rclpy applies the descriptor itself, before our callback, in its own words
        assert re.search(r'out of range\s+Min: 0\.0, Max: 5\.0', out_of_range), out_of_range
    # the open end of (0, 5], which a FloatingPointRange cannot say: the core refuses it with the table's reason
    assert open_end.startswith('Setting parameter failed:') and 'expected a number in (0, 5]' in open_end, open_end
    assert set_('/trajectory_planner', 'circle.period_s', '12.5') == 'Set parameter successful'
    after = graph.cli('param', 'get', '/trajectory_planner', 'circle.period_s', '--no-daemon').stdout.strip()
    assert after == 'Double value is: 12.5', after


# ---------------------------------------------------------------- a target pose from the command line
def test_topic_pub_target_pose_moves_the_servo(graph):
    from vsa_cubebot_control.transport import QoS, create_transport
    from vsa_cubebot_control.transport.messages import Float64MultiArray, PoseStamped
    probe = create_transport('pose_probe', backend='dds', domain_id=graph.domain)
    poses, commands = [], []
    probe.create_subscription(PoseStamped, '/cartesian_stiffness_servo/current_pose', poses.append, QoS.STREAM)
    probe.create_subscription(Float64MultiArray, '/effort_controller/commands', commands.append, QoS.STREAM)
    try:
        assert probe.spin_until(lambda: len(poses) > 20 and len(commands) > 20, 30), 'no pose / commands from the servo'
        start = poses[-1].pose
        tau_before = list(commands[-1].data)
        target = {'header': {'frame_id': 'base_link'},
                  'pose': {'position': {'x': start.position.x + 0.05, 'y': start.position.y, 'z': start.position.z},
                           'orientation': {'x': start.orientation.x, 'y': start.orientation.y,
                                           'z': start.orientation.z, 'w': start.orientation.w}}}
        graph.cli('topic', 'pub', '--once', '-w', '1', '/cartesian_stiffness_servo/target_pose',
                  'geometry_msgs/msg/PoseStamped', yaml.safe_dump(target, default_flow_style=True).strip(),
                  timeout=60)

        def moved():
            return poses[-1].pose.position.x - start.position.x > 0.02
        assert probe.spin_until(moved, 30), (f'x moved {poses[-1].pose.position.x - start.position.x:+.4f} m '
                                             f'towards a target 0.05 m away')
        tau_after = list(commands[-1].data)
        assert len(tau_after) == 7 and max(abs(a - b) for a, b in zip(tau_after, tau_before)) > 1.0, (tau_before,
                                                                                                      tau_after)
    finally:
        probe.shutdown()


# ---------------------------------------------------------------- USER_DATA next to a real rclpy node
RCLPY_NODE = '''
import rclpy, sys, time
rclpy.init()
node = rclpy.create_node('rclpy_reference')
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
'''


def test_service_endpoints_carry_the_user_data_of_a_real_rclpy_node():
    """Our parameter service endpoints vs. an rclpy node's (rmw_cyclonedds_cpp): same keys, same
    id layout, the same type hash per request / reply topic."""
    from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication, BuiltinTopicDcpsSubscription
    from cyclonedds.domain import DomainParticipant
    from vsa_cubebot_control.transport import create_transport
    from vsa_cubebot_control.transport.dds_backend import user_data_value
    domain = random.SystemRandom().randint(1, 200)
    ref = subprocess.Popen([sys.executable, '-c', RCLPY_NODE, '30'], env=ros2_env(domain),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ours = create_transport('dds_reference', backend='dds', domain_id=domain)
    dp = DomainParticipant(domain)
    readers = [BuiltinDataReader(dp, BuiltinTopicDcpsPublication), BuiltinDataReader(dp, BuiltinTopicDcpsSubscription)]
    seen = {}
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and len(seen) < 24:
            for r in readers:
                for s in r.take(N=500):
                    m = re.match(r'^(r[qr])/(rclpy_reference|dds_reference)/(\w+?)(Request|Reply)$', s.topic_name)
                    if m and m.group(3) in PARAM_SERVICES:
                        seen[(m.group(2), m.group(1), m.group(3))] = s.qos
            time.sleep(0.05)
    finally:
        ref.kill()
        ref.communicate()
        ours.shutdown()
    assert len(seen) == 24, sorted(seen)
    for (node, prefix, service), qos in seen.items():
        if node != 'dds_reference':
            continue
        theirs = seen[('rclpy_reference', prefix, service)]
        assert user_data_value(qos, 'typehash') == user_data_value(theirs, 'typehash'), (prefix, service)
        for q in (qos, theirs):
            sid = user_data_value(q, 'serviceid')
            assert sid is not None and re.fullmatch(r'( [0-9a-f]|[0-9a-f]{2})(\.[0-9a-f]{1,2}){15}', sid), sid


# ---------------------------------------------------------------- bags between rosbag2 and us
def our_cli(*args, domain: int, timeout: float = 120.0) -> subprocess.CompletedProcess:
    res = subprocess.run([sys.executable, '-m', 'vsa_cubebot_control.cli', *map(str, args)], capture_output=True,
                         text=True, timeout=timeout, env=ros2_env(domain))
    assert res.returncode == 0, f'vsa-cubebot {" ".join(map(str, args))} exited {res.returncode}:\n{res.stderr[-2000:]}'
    return res


def record_for(cmd, domain: int, seconds: float, ready: str, cwd=None) -> None:
    """Start a recorder, wait for the ``ready`` line in its output (it subscribed), record for
    ``seconds`` and stop it with SIGINT (as a user's Ctrl-C)."""
    import threading
    proc = subprocess.Popen(cmd, env=ros2_env(domain), cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and not any(ready in line for line in lines) and proc.poll() is None:
        time.sleep(0.1)
    assert any(ready in line for line in lines), f'{cmd[:3]} never said {ready!r}: {"".join(lines)[-2000:]}'
    time.sleep(seconds)
    proc.send_signal(signal.SIGINT)
    code = proc.wait(timeout=30)
    reader.join(10)
    out = ''.join(lines)
    assert code == 0, f'{cmd[:3]} exited {code}: {out[-2000:]}'
    assert_no_rmw_warnings(out, ' '.join(cmd[:3]))


def bag_info(path) -> dict:
    """``ros2 bag info`` (no graph needed) -> its fields and {topic: (type, count)}."""
    res = subprocess.run(['ros2', 'bag', 'info', str(path)], capture_output=True, text=True, timeout=60,
                         env=ros2_env(0))
    assert res.returncode == 0, res.stderr[-2000:]
    fields = dict(re.findall(r'^(\w[\w ]*?):\s+(.+)$', res.stdout, re.M))
    fields['topics'] = {t: (ty, int(n)) for t, ty, n in
                        re.findall(r'Topic: (\S+) \| Type: (\S+) \| Count: (\d+)', res.stdout)}
    return fields


class Listener:
    """A dds node on a fresh domain that counts what a player publishes."""

    def __init__(self, domain: int):
        from vsa_cubebot_control.transport import QoS, create_transport
        from vsa_cubebot_control.transport.messages import JointState, Path as PathMsg
        self.t = create_transport('bag_listener', backend='dds', domain_id=domain)
        self.joint_states, self.paths = [], []
        self.t.create_subscription(JointState, '/joint_states', self.joint_states.append,
                                   QoS('reliable', 'volatile', 'keep_last', 1000))
        self.t.create_subscription(PathMsg, '/circle/desired_path', self.paths.append, QoS.PLAN)


@pytest.fixture(scope='module')
def our_bag(graph, tmp_path_factory):
    """A short recording of the running graph by our own recorder (``vsa-cubebot record``)."""
    if graph.backend != 'dds':
        pytest.skip('bags: recorded once, from the dds graph')
    path = tmp_path_factory.mktemp('ours') / 'servo_run.mcap'
    our_cli('record', '-o', path, '--quiet', '--duration', '5', '/joint_states', '/circle/desired_path',
            '/cartesian_stiffness_servo/current_pose', domain=graph.domain)
    return path


def test_ros2_bag_info_reads_our_bag(our_bag):
    from vsa_cubebot_control.bags.reader import BagReader
    info = bag_info(our_bag)
    assert info['ROS Distro'] == 'jazzy', info
    assert info['Storage id'] == 'mcap'
    counts = {}
    for m in BagReader(our_bag).messages():
        counts[m.topic] = counts.get(m.topic, 0) + 1
    assert info['topics'] == {'/joint_states': ('sensor_msgs/msg/JointState', counts['/joint_states']),
                              '/circle/desired_path': ('nav_msgs/msg/Path', 1),
                              '/cartesian_stiffness_servo/current_pose': ('geometry_msgs/msg/PoseStamped',
                                                                          counts['/cartesian_stiffness_servo/current_pose'])}
    assert counts['/joint_states'] > 20 and int(info['Messages']) == sum(counts.values())


def test_ros2_bag_play_of_our_bag_uses_the_recorded_qos(our_bag):
    """rosbag2 republishes with the offered_qos_profiles our writer stored: the latched plan as
    reliable + transient-local (a late joiner gets it), the joint states volatile."""
    from vsa_cubebot_control.bags.reader import BagReader
    domain = random.SystemRandom().randint(1, 200)
    listener = Listener(domain)
    first = next(m for m in BagReader(our_bag).messages() if m.topic == '/joint_states')
    play = subprocess.Popen(['ros2', 'bag', 'play', str(our_bag), '--delay', '1.0',
                             '--topics', '/joint_states', '/circle/desired_path'],
                            env=ros2_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        qos = {}
        def seen():
            for topic in ('/joint_states', '/circle/desired_path'):
                qos[topic] = qos.get(topic) or listener.t.get_publishers_qos(topic)
            return all(qos.values()) and listener.joint_states and listener.paths
        assert listener.t.spin_until(seen, 60), (qos, len(listener.joint_states), len(listener.paths))
        code, _out, err = stop(play, signal.SIGINT, timeout=30) if play.poll() is None else (play.returncode, '', '')
    finally:
        if play.poll() is None:
            play.kill()
        listener.t.shutdown()
    assert_no_rmw_warnings(err, 'ros2 bag play')
    assert [(q.reliability, q.durability) for q in qos['/circle/desired_path']] == [('reliable', 'transient_local')]
    assert [(q.reliability, q.durability) for q in qos['/joint_states']] == [('reliable', 'volatile')]
    recorded = {bytes(m.data) for m in BagReader(our_bag).messages() if m.topic == '/joint_states'}
    assert first.topic == '/joint_states' and listener.joint_states[0].serialize() in recorded
    assert listener.joint_states[0].name == [f'joint{i}' for i in range(1, 8)]


def test_ros2_bag_record_is_read_by_analyze_and_replayed_by_replay(graph, tmp_path):
    if graph.backend != 'dds':
        pytest.skip('bags: recorded once, from the dds graph')
    record_for(['ros2', 'bag', 'record', '-s', 'mcap', '-o', 'rosbag2_run', '/joint_states',
                '/cartesian_stiffness_servo/current_pose'], graph.domain, 5.0,
               ready="Subscribed to topic '/joint_states'", cwd=tmp_path)
    bag_dir = tmp_path / 'rosbag2_run'
    info = bag_info(bag_dir)
    recorded = info['topics']['/joint_states'][1]
    assert recorded > 20, info
    report = json.loads(our_cli('analyze', bag_dir, '--json', domain=graph.domain).stdout)
    js = report['details']['results']['joint_states']
    assert js['messages'] == recorded and sorted(js['joints']) == [f'joint{i}' for i in range(1, 8)], js
    domain = random.SystemRandom().randint(1, 200)
    listener = Listener(domain)
    mcap_file = next(bag_dir.glob('*.mcap'))
    replay = subprocess.Popen([sys.executable, '-m', 'vsa_cubebot_control.cli', 'replay', str(mcap_file), '--quiet',
                               '--topics', '/joint_states', '--delay', '1.0'], env=ros2_env(domain),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        listener.t.spin_until(lambda: replay.poll() is not None, 90)
        listener.t.spin_until(lambda: len(listener.joint_states) >= recorded, 3)
    finally:
        code, _out, err = stop(replay, signal.SIGINT, timeout=30)
        listener.t.shutdown()
    assert code == 0, err[-2000:]
    # the replayer waits for subscribers before it starts, over a reliable KEEP_LAST 1000 reader: nothing lost
    assert len(listener.joint_states) == recorded, (len(listener.joint_states), recorded)
    assert listener.joint_states[0].name == [f'joint{i}' for i in range(1, 8)]
