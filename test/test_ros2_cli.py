"""The real ROS 2 command line (ros2cli on rmw_cyclonedds_cpp) against our nodes, on both backends.

One graph per backend (module-scoped: trajectory_planner, torque_arm_sim and
cartesian_stiffness_servo as separate processes on one random domain, and that domain's ros2
daemon), then the CLI calls users make, as they make them (through the daemon): ``ros2 node
list``, ``ros2 topic list -t / echo --once / hz / pub``, ``ros2 service list``, ``ros2 param list /
get / set / describe``. Each test makes its calls against both graphs side by side (a ros2 call
spends seconds in start-up and discovery, most of it waiting), and independent calls on one graph
side by side too. Every call, and each daemon, also FAILS on any rmw_cyclonedds warning in its
output (``Failed to parse type hash ... from USER_DATA '(null)'`` was printed once per service
endpoint of a dds node before the endpoints carried rmw's USER_DATA), and each graph's daemon must
be gone after ``ros2 daemon stop`` when the graph stops.
"""

import json
import math
import re
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest
import yaml
from proc_util import REPO, stop
from ros2_util import (DDS_SETUP_LOCK, RCLPY_MISSING, NodeGroup, Ros2Call, Ros2Daemon, assert_no_rmw_warnings,
                       daemon_pids, fresh_daemon_domain, fresh_domain, on_each, requires_ros2, ros2_env, stop_daemon)

from vsa_cubebot_control.transport.dds_backend import REPLY_MATCH_TIMEOUT_S

pytestmark = [requires_ros2, pytest.mark.integration, pytest.mark.slow]

NODES = ('trajectory_planner', 'torque_arm_sim', 'cartesian_stiffness_servo')
#: the servo loop at a 100 Hz state rate with a 0.5 s stale timeout and the sim's command timeout at
#: 2 s: at the 1 kHz defaults a loaded 2-core machine stalls the loop past the servo's 50 ms stale
#: timeout, the servo holds, and a target pose from `ros2 topic pub` moved nothing; with a 0.5 s
#: command timeout a stall of the rclpy servo made the sim apply zero torque, the arm fell until
#: joint6 was 3.6 rad past its limit, and the servo stayed in its fallback (the CLI sees the same
#: topics). No check here depends on the rate, and every subscriber of the stream (the servo,
#: ``ros2 topic hz``, the probes and the recorders) costs CPU per message
NODE_ARGS = {'trajectory_planner': ['--params-file', str(REPO / 'config' / 'circle_drawing.yaml')],
             'torque_arm_sim': ['--ros-args', '-p', 'command_timeout:=2.0', '-p', 'publish_rate_hz:=100.0'],
             'cartesian_stiffness_servo': ['--ros-args', '-p', 'stale_timeout:=0.5']}
#: a topic each node of NODES publishes: the graph is up once all three have a publisher
NODE_TOPICS = {'trajectory_planner': '/circle/desired_path', 'torque_arm_sim': '/joint_states',
               'cartesian_stiffness_servo': '/effort_controller/commands'}
PARAM_SERVICES = ('describe_parameters', 'get_parameter_types', 'get_parameters', 'list_parameters',
                  'set_parameters', 'set_parameters_atomically')
HZ_TOPIC = '/cartesian_stiffness_servo/current_pose'
#: the calls that only read the graph, all started side by side once a graph is ready (each mostly
#: starts ros2 and waits for discovery); the tests check their results (Graph.early_result). The
#: parameter calls first: each of them has ros2param's 5 s to find the services once it runs
EARLY_CALLS = {
    'param list': ('param', 'list', '/cartesian_stiffness_servo'),
    'param get': ('param', 'get', '/cartesian_stiffness_servo', 'joints'),
    'param describe servo': ('param', 'describe', '/cartesian_stiffness_servo', 'damping_ratio', 'arm',
                             'publish_divider'),
    'param describe sim': ('param', 'describe', '/torque_arm_sim', 'physics_rate_hz', 'command_timeout'),
    'topic list': ('topic', 'list', '-t'),
    'service list': ('service', 'list', '-t'),
    # (a short --spin-time: echo waits for its first message anyway)
    'echo': ('topic', 'echo', '/joint_states', '--once', '--full-length', '--spin-time', '0.1'),
}


class Graph:
    """The three node processes of one backend, the ros2 daemon of their domain (started by
    :func:`_ready`) and the ros2 CLI on that domain."""

    def __init__(self, backend: str) -> None:
        self.backend = backend
        self.nodes = NodeGroup(backend, NODE_ARGS, domain=fresh_daemon_domain())
        self.domain = self.nodes.domain
        self.daemon = None
        self.early = {}
        self.recording = None
        self.hz = None
        self.hz_lines = []
        self.closed = False

    def early_result(self, key: str) -> subprocess.CompletedProcess:
        """The result of the EARLY_CALLS call ``key``, started when the graph was ready (rmw warnings checked)."""
        return self.early[key].result(timeout=120)

    def cli(self, *args, timeout: float = 90.0, check: bool = True) -> subprocess.CompletedProcess:
        """``ros2 ARGS`` on this graph's domain (rmw warnings checked)."""
        return Ros2Call(*args, domain=self.domain).result(timeout=timeout, check=check)

    def clis(self, *calls, timeout: float = 90.0, check: bool = True) -> list:
        """Independent ``ros2`` calls side by side; their CompletedProcesses in order."""
        started = [Ros2Call(*args, domain=self.domain) for args in calls]
        return [c.result(timeout=timeout, check=check) for c in started]

    def start_hz(self) -> None:
        """``ros2 topic hz`` of the servo's pose stream from now on (averaging over all it receives);
        each stdout line with the time it was read."""
        self.hz_lines, self._hz_err = [], []
        self.hz = hz = subprocess.Popen(['ros2', 'topic', 'hz', HZ_TOPIC, '--window', '100000', '--spin-time', '0.1'],
                                        env=ros2_env(self.domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                        text=True, stdin=subprocess.DEVNULL)
        self._hz_readers = [threading.Thread(target=lambda: self.hz_lines.extend((time.monotonic(), line)
                                                                                 for line in hz.stdout), daemon=True),
                            threading.Thread(target=lambda: self._hz_err.append(hz.stderr.read()), daemon=True)]
        for reader in self._hz_readers:
            reader.start()

    def stop_hz(self) -> str:
        """Stop ``ros2 topic hz`` (SIGINT; killed after 20 s) and return its stderr."""
        if self.hz is None:
            return ''
        self.hz.send_signal(signal.SIGINT)
        try:
            self.hz.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.hz.kill()
            self.hz.wait()
        for reader in self._hz_readers:
            reader.join(10)
        self.hz = None
        return ''.join(self._hz_err)

    def close(self) -> tuple:
        """Stop hz, the nodes, then the daemon: (the nodes' outputs, the daemon's failure or None)."""
        self.closed = True
        self.stop_hz()
        for call in self.early.values():   # (those of deselected tests)
            call.kill()
        outputs = self.nodes.close()
        return outputs, stop_daemon(self.daemon, self.domain)


def _ready(g: 'Graph') -> 'Graph':
    """Start the domain's ros2 daemon, wait until each node's publisher is discovered (an in-process
    dds participant: no CLI start-up per try), then until ``ros2 node list`` (through the daemon, as
    users call it) lists the graph's three nodes."""
    from vsa_cubebot_control.transport import create_transport
    g.daemon = Ros2Daemon(g.domain)
    with DDS_SETUP_LOCK:
        probe = create_transport('ready_probe', backend='dds', domain_id=g.domain)
    try:
        def publishing():
            g.nodes.check_alive()
            return all(probe.get_publishers_qos(topic) for topic in NODE_TOPICS.values())
        probe.spin_until(publishing, 120)
    finally:
        with DDS_SETUP_LOCK:
            probe.shutdown()
    deadline = time.monotonic() + 120
    names = set()
    while time.monotonic() < deadline:
        g.nodes.check_alive()
        names = set(g.cli('node', 'list', '--all').stdout.split())
        if all('/' + n in names for n in NODES):
            break
    assert all('/' + n in names for n in NODES), f'ros2 node list saw {sorted(names)}'
    g.nodes.check_alive()
    g.early = {key: Ros2Call(*args, domain=g.domain) for key, args in EARLY_CALLS.items()}
    return g


class Graphs(dict):
    """{backend: Graph or the exception that stopped it}; :meth:`stop` ends a graph's node processes."""

    def __init__(self, started: dict) -> None:
        super().__init__()
        self.started = started

    def recorded(self, *backends: str) -> None:
        """Wait until the bag recordings of these graphs (the dds one: :func:`record_bags`) have ended
        (their failures are the bag tests')."""
        from concurrent.futures import wait
        wait([g.recording for b, g in self.started.items()
              if g.recording is not None and (b in backends or not backends)])

    def stop(self, *backends: str) -> None:
        """SIGINT to all nodes of these backends' graphs (default: every one still running), side by
        side; each node must exit 0 without a traceback."""
        graphs = {b: g for b, g in self.started.items() if (b in backends or not backends) and not g.closed}
        if not graphs:
            return
        self.recorded(*graphs)
        with ThreadPoolExecutor(len(graphs)) as pool:
            outputs = dict(zip(graphs, pool.map(lambda g: g.close(), graphs.values())))
        for backend, (per_node, _daemon_failed) in outputs.items():
            graphs[backend].nodes.assert_clean(per_node)
        for backend, (_per_node, daemon_failed) in outputs.items():
            if daemon_failed is not None:
                raise AssertionError(f'{backend} graph: {daemon_failed}') from daemon_failed


@pytest.fixture(scope='module')
def graphs(tmp_path_factory):
    """Both backends' graphs, started side by side (each on its own domain), each ready (a
    :class:`Graphs`), their EARLY_CALLS started, and the dds graph's bags being recorded
    (:func:`record_bags`, in a thread). Their nodes use CPU for as long as they run: the last test
    that uses a graph stops it (test_topic_pub...), the module's end whatever still runs."""
    backends = ['dds'] + ([] if RCLPY_MISSING else ['ros'])
    ready = Graphs({b: Graph(b) for b in backends})
    recorder = ThreadPoolExecutor(1)
    try:
        with ThreadPoolExecutor(len(backends)) as pool:
            futures = {b: pool.submit(_ready, g) for b, g in ready.started.items()}
            for b, f in futures.items():
                try:
                    ready[b] = f.result()
                except Exception as exc:  # noqa: BLE001 - that backend's checks fail with it, the other's run
                    ready[b] = exc
                else:
                    if b == 'dds':
                        ready[b].recording = recorder.submit(record_bags, ready[b], tmp_path_factory)
        yield ready
    finally:
        try:
            ready.stop()
        finally:
            recorder.shutdown()


def on_both(graphs, check):
    """``check(graph)`` on every backend's graph side by side (a failure names its backend)."""
    def run(g):
        if isinstance(g, Exception):
            raise g
        assert not g.closed, f'the {g.backend} graph was stopped by an earlier test, its last user (see graphs())'
        return check(g)
    return on_each(graphs, run)


# The two tests without a graph come first: the module's graphs start with the first test that
# uses them and run until the module ends.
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
    domain = fresh_domain()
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


# ---------------------------------------------------------------- lopsided discovery, real rmw client
#: a dds server (our backend, default loopback config) whose reply path is watched: for each request
#: whether its client's reply reader had matched when it came in ('pending' = lopsided discovery)
#: and how it ended. REPLY_MATCH_TIMEOUT_S comes from argv (0 = the knob that disables the wait).
LOPSIDED_SERVER = """
import sys, threading, time
import vsa_cubebot_control.transport.dds_backend as db
from vsa_cubebot_control.transport import create_transport
db.REPLY_MATCH_TIMEOUT_S = float(sys.argv[1])
first = {}
state = db._PendingReply.client_state
def watched(reply):   # _send_reply asks once per try: matched = sent now, pending = queued or dropped
    s = state(reply)
    if reply.data not in first:
        first[reply.data] = s
        if s == db._CLIENT_PENDING:
            print('LOPSIDED', flush=True)
    elif first[reply.data] == db._CLIENT_PENDING and s == db._CLIENT_MATCHED:
        print('ANSWERED_AFTER_WAIT', flush=True)
    if s == db._CLIENT_PENDING and time.monotonic() >= reply.deadline:
        print('DROPPED', flush=True)
    return s
db._PendingReply.client_state = watched
t = create_transport('lopsided_server', backend='dds')
print('READY', flush=True)
closed = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), closed.set()), daemon=True).start()
t.spin_until(closed.is_set, 600)
"""
#: a real rclpy client (rmw_cyclonedds_cpp) that makes a fresh service client per call and sends its
#: request the moment the service is ready from its side, until its stdin closes (or 200 calls)
LOPSIDED_CLIENT = """
import select, sys, time
import rclpy
from rcl_interfaces.srv import GetParameters
rclpy.init()
node = rclpy.create_node('lopsided_client')
answered = lost = 0
for i in range(200):
    if select.select([sys.stdin], [], [], 0)[0]:
        break
    cli = node.create_client(GetParameters, '/lopsided_server/get_parameters')
    end = time.monotonic() + 30
    while not cli.service_is_ready() and time.monotonic() < end:
        time.sleep(0.0005)
    future = cli.call_async(GetParameters.Request(names=['use_sim_time']))
    end = time.monotonic() + 2.0
    while not future.done() and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)
    answered, lost = answered + future.done(), lost + (not future.done())
    node.destroy_client(cli)
print('CALLS', answered, lost, flush=True)
"""
#: the client's Cyclone (inline config after the loopback file): it drops 30 % of the packets it
#: sends, so its reply reader's discovery often reaches the server after its request does, and
#: heartbeats every 10 ms so that the lost discovery data is resent well within the 100 ms bound
LOSSY_CLIENT = ('<Internal><Test><XmitLossiness>300</XmitLossiness></Test>'
                '<HeartbeatInterval min="5ms" minsched="5ms">10ms</HeartbeatInterval></Internal>')
#: and the server asks for resent data 5 ms after it sees a gap (Cyclone's default waits 100 ms)
QUICK_NACK = '<Internal><NackDelay>5ms</NackDelay></Internal>'


def lopsided_run(wait_s: float, lopsided_wanted: int = 3, timeout: float = 150.0) -> dict:
    """Fresh real-rmw clients against a watched dds server until the server has seen
    ``lopsided_wanted`` requests arrive before their reply readers matched (or 200 calls)."""
    import threading
    from ros2_util import LOOPBACK_URI
    domain = fresh_domain()
    server_env = dict(ros2_env(domain), CYCLONEDDS_URI=LOOPBACK_URI + ',' + QUICK_NACK)
    server = subprocess.Popen([sys.executable, '-c', LOPSIDED_SERVER, str(wait_s)], env=server_env, text=True,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    events, client, reader = [], None, None
    try:
        assert server.stdout.readline().strip() == 'READY', server.stderr.read()[-2000:]
        reader = threading.Thread(target=lambda: events.extend(line.strip() for line in server.stdout), daemon=True)
        reader.start()
        client = subprocess.Popen([sys.executable, '-c', LOPSIDED_CLIENT], text=True, stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  env=dict(ros2_env(domain), CYCLONEDDS_URI=LOOPBACK_URI + ',' + LOSSY_CLIENT))
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and client.poll() is None and events.count('LOPSIDED') < lopsided_wanted:
            time.sleep(0.05)
        out, err = client.communicate('stop\n', timeout=60)
        assert client.returncode == 0, err[-2000:]
        assert_no_rmw_warnings(err, 'rclpy client')
        answered, lost = map(int, re.search(r'CALLS (\d+) (\d+)', out).groups())
    finally:
        if client is not None and client.poll() is None:
            client.kill()
        server.communicate('', timeout=30)
        if reader is not None:
            reader.join(10)
    return {'answered': answered, 'lost': lost, 'lopsided': events.count('LOPSIDED'),
            'answered_after_wait': events.count('ANSWERED_AFTER_WAIT'), 'dropped': events.count('DROPPED')}


def test_lopsided_discovery_with_the_real_rmw_loses_no_reply_and_does_without_the_wait():
    """A real rmw_cyclonedds client whose request reaches our dds server before the server has
    discovered the client's reply reader (lopsided discovery, made likely by a lossy client): the
    reply waits for that reader and arrives. With the wait set to 0 (the knob), those replies are
    lost: what happened before the wait existed."""
    with ThreadPoolExecutor(2) as pool:   # the two runs side by side, each on its own domain
        with_wait, without = pool.map(lopsided_run, [REPLY_MATCH_TIMEOUT_S, 0.0])
    assert with_wait['lopsided'] >= 3, with_wait          # the condition was reproduced
    # every lost reply was dropped only after the full bound (as rmw_cyclonedds drops it), and
    # replies to requests that came before their reader matched did reach the client
    assert with_wait['lost'] == with_wait['dropped'] and with_wait['answered_after_wait'] >= 1, with_wait
    assert without['lopsided'] >= 3 and without['answered_after_wait'] == 0, without
    assert without['lost'] >= without['lopsided'] == without['dropped'], without   # each one lost


# ---------------------------------------------------------------- graph listings
def test_node_topic_and_service_lists(graphs):
    def check(graph):
        topics, services = (graph.early_result(key).stdout for key in ('topic list', 'service list'))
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
        graph.nodes.check_alive()   # (the daemon lists a crashed node's endpoints until its lease ends)
    on_both(graphs, check)


def test_topic_echo_joint_states_once(graphs):
    def check(graph):
        out = graph.early_result('echo').stdout
        msg = yaml.safe_load(out.split('\n---')[0])
        assert msg['name'] == [f'joint{i}' for i in range(1, 8)]
        assert len(msg['position']) == 7 and all(math.isfinite(v) for v in msg['position'])
        assert msg['header']['stamp']['sec'] > 1_600_000_000  # wall time of this run, not zero
    on_both(graphs, check)


def test_topic_hz_matches_a_probe_on_the_same_topic(graphs):
    """``ros2 topic hz`` of the servo's pose stream vs. our own dds subscriber on the same topic, over
    the same seconds: hz's last average covers every message since its first one (which came at most
    about 1 s before its first line), ours the stamps from 0.5 s before hz's first line to its last."""
    from vsa_cubebot_control.transport import QoS, create_transport
    from vsa_cubebot_control.transport.messages import PoseStamped

    def check(graph):
        stamps = []
        with DDS_SETUP_LOCK:
            probe = create_transport('hz_probe', backend='dds', domain_id=graph.domain)
            probe.create_subscription(PoseStamped, HZ_TOPIC, lambda m: stamps.append(time.monotonic()), QoS.STREAM)
        try:
            assert probe.spin_until(lambda: len(stamps) > 1, 60), 'no pose from the servo'
            graph.start_hz()

            def averages():
                return [t for t, line in graph.hz_lines if 'average rate' in line]
            # hz's first average (it starts slowly on a loaded machine), then 2 s of them (a few hundred poses)
            probe.spin_until(lambda: averages() and averages()[-1] > averages()[0] + 2.0, 120)
        finally:
            err = graph.stop_hz()
            with DDS_SETUP_LOCK:
                probe.shutdown()
        out = ''.join(line for _t, line in graph.hz_lines)
        assert_no_rmw_warnings(err, 'ros2 topic hz')
        rates = [(t, float(r)) for t, line in graph.hz_lines for r in re.findall(r'average rate: ([0-9.]+)', line)]
        assert len(rates) > 1, f'ros2 topic hz printed no rates:\n{out[-1000:]}\n{err[-1000:]}'
        (t_first, _), (t_last, theirs) = rates[0], rates[-1]
        span = [s for s in stamps if t_first - 0.5 <= s <= t_last]
        ours = (len(span) - 1) / (span[-1] - span[0])
        assert ours > 1, f'the servo published its pose at only {ours:.1f} Hz'
        assert 0.6 * ours < theirs < 1.4 * ours, f'ros2 topic hz says {theirs:.1f} Hz, our subscriber {ours:.1f} Hz'
    on_both(graphs, check)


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


def test_real_rmw_sees_the_qos_and_types_our_msg_docs_promise(graphs):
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

    def check(graph):
        res = subprocess.run([sys.executable, '-c', RCLPY_GRAPH_QOS, *expected_publishers], capture_output=True,
                             text=True, timeout=120, env=ros2_env(graph.domain))
        assert res.returncode == 0, res.stderr[-2000:]
        assert_no_rmw_warnings(res.stderr, 'rclpy graph query')
        found = json.loads(res.stdout.strip().splitlines()[-1])
        for topic, node in expected_publishers.items():
            type_, reliability, durability, depth = pages[topic]
            if (reliability, durability) == ('RELIABLE', 'VOLATILE'):   # msg_docs/README: publishers keep >= 1000
                depth = max(depth, 1000)
            assert found.get(topic) == [[node, type_, reliability, durability, 'KEEP_LAST', depth]], \
                (topic, found.get(topic))
    on_both(graphs, check)


# ---------------------------------------------------------------- parameters
def test_param_list_get_describe(graphs):
    def check(graph):
        listed, got, described, sim = (graph.early_result(key).stdout for key in (
            'param list', 'param get', 'param describe servo', 'param describe sim'))
        names = set(listed.split())
        assert {'algorithm', 'stiffness', 'damping_ratio', 'joints', 'use_sim_time'} <= names, listed
        # config/cartesian_stiffness_servo.yaml's default joint order, as a string array
        assert got.strip() == ("String values are: ['joint1', 'joint2', 'joint3', 'joint4', 'joint5', 'joint6', "
                               "'joint7']"), got
        assert re.search(r'Parameter name: damping_ratio\n\s+Type: double\n\s+Description: .*\(0, 5\]', described), \
            described
        assert re.search(r'Parameter name: arm\n\s+Type: string\n(.*\n)*?\s+Read only: true', described), described
        # the ranges of servo/parameters.py as FloatingPointRange / IntegerRange
        assert re.search(r'Parameter name: damping_ratio\n(.*\n)*?\s+Min value: 0\.0\n\s+Max value: 5\.0\n',
                         described), described
        assert re.search(r'Parameter name: publish_divider\n\s+Type: integer\n(.*\n)*?\s+Min value: 1\n'
                         r'\s+Max value: 1000000\n', described), described
        # torque_arm_sim's table: [1000, 20000] Hz, read-only; command_timeout (0, inf] s, the open end in the text
        assert re.search(r'Parameter name: physics_rate_hz\n(.*\n)*?\s+Read only: true\n(.*\n)*?\s+Min value: 1000\.0\n'
                         r'\s+Max value: 20000\.0\n', sim), sim
        assert re.search(r'Parameter name: command_timeout\n\s+Type: double\n\s+Description: .*\(s, in \(0, inf\]\)\n'
                         r'(.*\n)*?\s+Min value: 0\.0\n\s+Max value: inf\n', sim), sim
    on_both(graphs, check)


def test_param_set_rejections_show_our_reason_and_accepts_valid_values(graphs):
    graphs.recorded()   # (the accepted value re-plans: a second latched plan in a bag still recording)

    def check(graph):
        # the four rejected values and an accepted one (another parameter) side by side: a rejection
        # changes nothing; then the accepted one's get
        unreachable, wrong_type, out_of_range, open_end, accepted = ((r.stdout + r.stderr).strip() for r in graph.clis(
            ('param', 'set', '/trajectory_planner', 'circle.radius_mm', '2000.0'),
            ('param', 'set', '/cartesian_stiffness_servo', 'damping_ratio', 'soft'),
            ('param', 'set', '/cartesian_stiffness_servo', 'damping_ratio', '7.0'),
            ('param', 'set', '/cartesian_stiffness_servo', 'damping_ratio', '0.0'),
            ('param', 'set', '/trajectory_planner', 'circle.period_s', '12.5')))
        # the planner refuses a circle it cannot reach and says why: the point and the reachable band
        assert unreachable.startswith('Setting parameter failed:'), unreachable   # (ros2 param set: on stderr)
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
        assert accepted == 'Set parameter successful', accepted
        after = graph.cli('param', 'get', '/trajectory_planner', 'circle.period_s').stdout.strip()
        assert after == 'Double value is: 12.5', after
    on_both(graphs, check)


# ---------------------------------------------------------------- a target pose from the command line
def test_topic_pub_target_pose_moves_the_servo(graphs):
    from vsa_cubebot_control.transport import QoS, create_transport
    from vsa_cubebot_control.transport.messages import DiagnosticArray, Float64MultiArray, PoseStamped

    def check(graph):
        poses, commands, diag = [], [], {}

        def on_diag(msg):   # the nodes' last status, for the failure message
            for status in msg.status:
                diag[status.name] = (status.message, {kv.key: kv.value for kv in status.values})
        with DDS_SETUP_LOCK:
            probe = create_transport('pose_probe', backend='dds', domain_id=graph.domain)
            probe.create_subscription(PoseStamped, '/cartesian_stiffness_servo/current_pose', poses.append, QoS.STREAM)
            probe.create_subscription(Float64MultiArray, '/effort_controller/commands', commands.append, QoS.STREAM)
            probe.create_subscription(DiagnosticArray, '/diagnostics', on_diag, QoS.STREAM)
        try:
            assert probe.spin_until(lambda: len(poses) > 10 and len(commands) > 20, 30), 'no pose / commands'
            start = poses[-1].pose
            tau_before = list(commands[-1].data)
            target = {'header': {'frame_id': 'base_link'},
                      'pose': {'position': {'x': start.position.x + 0.05, 'y': start.position.y, 'z': start.position.z},
                               'orientation': {'x': start.orientation.x, 'y': start.orientation.y,
                                               'z': start.orientation.z, 'w': start.orientation.w}}}
            # -w 1 waits until the publisher has matched the servo's reader; the reader may match it a
            # moment later (discovery is not symmetric), and the sample is resent to it then: --once alone
            # exits 0.1 s after publishing, and on a loaded machine the target was lost (both backends)
            # (its --spin-time short: -w waits for the match anyway)
            pub = Ros2Call('topic', 'pub', '--once', '-w', '1', '--keep-alive', '3', '--spin-time', '0.1',
                           '/cartesian_stiffness_servo/target_pose', 'geometry_msgs/msg/PoseStamped',
                           yaml.safe_dump(target, default_flow_style=True).strip(), domain=graph.domain)
            pubs.append(pub)

            def moved():
                return poses[-1].pose.position.x - start.position.x > 0.02
            n0 = len(poses)
            assert probe.spin_until(moved, 120), (f'x moved {poses[-1].pose.position.x - start.position.x:+.4f} m '
                                                  f'towards a target 0.05 m away ({len(poses) - n0} poses since; ros2 '
                                                  f'topic pub {"ended" if pub.done() else "runs"}); '
                                                  f'diagnostics: {str(diag)[:3000]}')
            tau_after = list(commands[-1].data)
            assert len(tau_after) == 7 and max(abs(a - b) for a, b in zip(tau_after, tau_before)) > 1.0, \
                (tau_before, tau_after)
        finally:
            with DDS_SETUP_LOCK:
                probe.shutdown()
    # one graph after the other: with both servo loops and their probes at once, a loaded 2-core machine
    # stalled the rclpy loop (no pose for 2 minutes) in one run. The rclpy graph first: no later test
    # uses it, and its nodes (the sim's 1 kHz rclpy timer: half a core) stop once its servo moved, while
    # its `ros2 topic pub` still keeps alive (it has sent its sample: the servo acted on it); so does the
    # dds graph (the last test that uses it, its bags recorded by then); each pub's exit (0, no rmw
    # warning) is checked at the end
    # (a graph's stop -- SIGINT, its nodes' exits, ros2 daemon stop -- runs beside the next graph's check)
    pubs, stops = [], []
    try:
        with ThreadPoolExecutor(len(graphs)) as stopper:
            for backend in sorted(graphs, key=lambda b: b != 'ros'):
                on_both({backend: graphs[backend]}, check)
                stops.append(stopper.submit(graphs.stop, backend))
        for stopped in stops:
            stopped.result()
        for pub in pubs:
            pub.result(timeout=60)
    finally:
        for pub in pubs:
            pub.kill()


def test_the_cli_calls_went_through_each_graphs_daemon_and_no_daemon_outlives_its_graph(graphs):
    """The calls above were answered by each domain's ros2 daemon (its log lists the graph queries
    it served), and once a graph has stopped (test_topic_pub... stops both), ``ros2 daemon stop``
    has ended its daemon: no process of it is left and ``ros2 daemon status`` says so."""
    graphs.stop()   # (a no-op after test_topic_pub...)
    status = {backend: Ros2Call('daemon', 'status', domain=graph.domain) for backend, graph in graphs.started.items()}
    for backend, graph in graphs.started.items():
        assert graph.daemon is not None and len(graph.daemon.pids) == 1, backend
        served = graph.daemon.final_log
        for query in ('get_node_names_and_namespaces', 'get_topic_names_and_types', 'get_service_names_and_types'):
            assert query in served, (backend, query, served[-2000:])
        assert daemon_pids(graph.domain) == [], (backend, daemon_pids(graph.domain))
        said = status[backend].result().stdout.strip()
        assert said == 'The daemon is not running', (backend, said)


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


def record_bags(graph, tmp_path_factory) -> dict:
    """Two short recordings of the running dds graph, made side by side: ``ours`` by our own recorder
    (``vsa-cubebot record``) and ``rosbag2`` by ``ros2 bag record -s mcap`` (a folder); {name: path}.
    Made while the first tests of the graphs run (the graphs fixture starts it): nothing before
    test_param_set... changes a parameter (that test waits for them), so the latched plan is recorded once."""
    ours = tmp_path_factory.mktemp('ours') / 'servo_run.mcap'
    theirs = tmp_path_factory.mktemp('rosbag2')
    with ThreadPoolExecutor(2) as pool:
        made = [pool.submit(our_cli, 'record', '-o', ours, '--quiet', '--duration', '2', '/joint_states',
                            '/circle/desired_path', '/cartesian_stiffness_servo/current_pose', domain=graph.domain),
                pool.submit(record_for, ['ros2', 'bag', 'record', '-s', 'mcap', '-o', 'rosbag2_run', '/joint_states',
                                         '/cartesian_stiffness_servo/current_pose'], graph.domain, 2.0,
                            ready="Subscribed to topic '/joint_states'", cwd=theirs)]
        for future in made:
            future.result()
    return {'ours': ours, 'rosbag2': theirs / 'rosbag2_run'}


@pytest.fixture(scope='module')
def bags(graphs):
    """The dds graph's two recordings (:func:`record_bags`). The bag tests need nothing else of the
    graphs and come last in this module: the dds graph stops here, if no test did before."""
    graph = graphs['dds']
    if isinstance(graph, Exception):
        raise graph
    made = graph.recording.result()
    graphs.stop('dds')
    return made


@pytest.fixture(scope='module')
def our_bag(bags):
    return bags['ours']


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
    domain = fresh_domain()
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


def test_ros2_bag_record_is_read_by_analyze_and_replayed_by_replay(bags):
    """``ros2 bag record -s mcap`` of the dds graph (the ``bags`` fixture): our ``analyze`` reads it and our
    ``replay`` republishes every joint state of it."""
    bag_dir = bags['rosbag2']
    domain = fresh_domain()
    listener = Listener(domain)
    mcap_file = next(bag_dir.glob('*.mcap'))
    replay = subprocess.Popen([sys.executable, '-m', 'vsa_cubebot_control.cli', 'replay', str(mcap_file), '--quiet',
                               '--topics', '/joint_states', '--delay', '1.0'], env=ros2_env(domain),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # ros2 bag info and our analyze of the bag side by side with the replay (each mostly starts up)
    with ThreadPoolExecutor(2) as pool:
        info_f = pool.submit(bag_info, bag_dir)
        analyzed = pool.submit(our_cli, 'analyze', bag_dir, '--json', domain=fresh_domain())
        try:
            listener.t.spin_until(lambda: replay.poll() is not None, 90)
            info = info_f.result()
            recorded = info['topics']['/joint_states'][1]
            listener.t.spin_until(lambda: len(listener.joint_states) >= recorded, 3)
        finally:
            code, _out, err = stop(replay, signal.SIGINT, timeout=30)
            listener.t.shutdown()
        report = json.loads(analyzed.result().stdout)
    assert recorded > 20, info
    js = report['details']['results']['joint_states']
    assert js['messages'] == recorded and sorted(js['joints']) == [f'joint{i}' for i in range(1, 8)], js
    assert code == 0, err[-2000:]
    # the replayer waits for subscribers before it starts, over a reliable KEEP_LAST 1000 reader: nothing lost
    assert len(listener.joint_states) == recorded, (len(listener.joint_states), recorded)
    assert listener.joint_states[0].name == [f'joint{i}' for i in range(1, 8)]
