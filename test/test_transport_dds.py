"""The dds backend: real processes over loopback, rmw conventions, QoS matching, parameters.

Every test module picks its own random ROS_DOMAIN_ID so parallel runs on this machine do not
cross-talk.
"""

import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field

import pytest
from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as t

from proc_util import check_decoder_subscription, check_timer_reset, fresh_domain, make_env, spin_until, stop
from vsa_cubebot_control.transport import QoS, SetParametersResult, create_transport
from vsa_cubebot_control.transport.messages import JointState, Parameter, ParameterValue, String, type_hash
from vsa_cubebot_control.transport.messages import SetParametersResult as SetParametersResultMsg

pytestmark = pytest.mark.integration

DOMAIN = fresh_domain()


@pytest.fixture(scope='module')
def env():
    return make_env(DOMAIN)


def spawn(env, kind, *params, transport='dds'):
    args = [sys.executable, '-m', 'vsa_cubebot_control.transport.demo_nodes', kind, '--transport', transport,
            '--ros-args']
    for p in params:
        args += ['-p', p]
    return subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def node(name, ns='/', **params):
    return create_transport(name, ns, backend='dds', parameter_overrides=[f'{k}:={v}' for k, v in params.items()],
                            domain_id=DOMAIN)


# ---------------------------------------------------------------- two processes


@pytest.mark.slow
def test_two_processes_talk_and_exit_cleanly(env):
    talker = spawn(env, 'talker', 'rate_hz:=50.0')
    try:
        listener = spawn(env, 'listener', 'count:=20')
        out, err = listener.communicate(timeout=30)
        assert listener.returncode == 0, err
        lines = [ln for ln in out.splitlines() if ln.startswith('RECEIVED')]
        assert len(lines) == 20 and 'DONE 20' in out
        numbers = [int(ln.split()[-1]) for ln in lines]
        assert numbers == sorted(numbers) and len(set(numbers)) == 20  # in order, no duplicates
    finally:
        code, _, err = stop(talker, signal.SIGTERM, timeout=10)
    assert code == 0, err  # SIGTERM: clean shutdown, status 0


@pytest.mark.slow
def test_sigint_stops_a_node_cleanly(env):
    talker = spawn(env, 'talker')
    # wait until the node is up (a fixed sleep fails on a loaded machine: SIGINT during imports)
    seen = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and talker.poll() is None:
        line = talker.stderr.readline()
        seen.append(line)
        if 'started on the dds transport' in line:
            break
    assert 'started on the dds transport' in ''.join(seen), ''.join(seen)
    time.sleep(0.3)  # spinning, publishing
    code, _, err = stop(talker, signal.SIGINT, timeout=10)
    err = ''.join(seen) + err
    assert code == 0 and 'Traceback' not in err, err


# ---------------------------------------------------------------- rmw conventions seen by plain DDS


@dataclass
class RawString(IdlStruct, typename='std_msgs::msg::dds_::String_'):
    data: str = ''


@dataclass
class RawGid(IdlStruct, typename='rmw_dds_common::msg::dds_::Gid_'):
    data: t.array[t.uint8, 16] = bytes(16)


@dataclass
class RawNodeInfo(IdlStruct, typename='rmw_dds_common::msg::dds_::NodeEntitiesInfo_'):
    node_namespace: t.bounded_str[256] = ''  # string<=256 in rmw_dds_common/msg/NodeEntitiesInfo
    node_name: t.bounded_str[256] = ''
    reader_gid_seq: t.sequence[RawGid] = field(default_factory=list)
    writer_gid_seq: t.sequence[RawGid] = field(default_factory=list)


@dataclass
class RawParticipantInfo(IdlStruct, typename='rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_'):
    gid: RawGid = field(default_factory=RawGid)
    node_entities_info_seq: t.sequence[RawNodeInfo] = field(default_factory=list)


@pytest.mark.slow
def test_plain_cyclonedds_reader_sees_rmw_conventions(env):
    """A reader knowing only rmw naming (rt/, dds_ type names) receives our topic; the endpoint
    carries the typehash, the participant the enclave, and ros_discovery_info names the node."""
    from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsParticipant, BuiltinTopicDcpsPublication
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from vsa_cubebot_control.transport.dds_backend import ensure_cyclonedds_config

    ensure_cyclonedds_config()
    talker = spawn(env, 'talker', 'rate_hz:=20.0', 'topic:=/raw_check')
    try:
        dp = DomainParticipant(DOMAIN)
        reader = DataReader(dp, Topic(dp, 'rt/raw_check', RawString),
                            qos=Qos(Policy.Reliability.Reliable(10**9), Policy.History.KeepLast(10)))
        info_reader = DataReader(dp, Topic(dp, 'ros_discovery_info', RawParticipantInfo), qos=Qos(
            Policy.Reliability.Reliable(10**9), Policy.Durability.TransientLocal, Policy.History.KeepLast(1)))
        pubs = BuiltinDataReader(dp, BuiltinTopicDcpsPublication)
        parts = BuiltinDataReader(dp, BuiltinTopicDcpsParticipant)
        got, infos = [], []
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and (len(got) < 3 or not infos):
            got += [s.data for s in reader.take(N=10)]
            infos += [s for s in info_reader.take(N=10) if any(n.node_name == 'talker'
                                                                 for n in s.node_entities_info_seq)]
            time.sleep(0.05)
        assert len(got) >= 3 and all(g.startswith('hello ') for g in got)
        writer = [p for p in pubs.read(N=1000) if p.topic_name == 'rt/raw_check']
        assert writer and writer[0].type_name == 'std_msgs::msg::dds_::String_'
        assert writer[0].qos[Policy.Userdata].data == f'typehash={type_hash(String)};'.encode()
        # ros_discovery_info: our node, its writer's GID = the DCPSPublication key of that writer
        assert infos, 'no ros_discovery_info sample naming the talker'
        entry = [n for n in infos[-1].node_entities_info_seq if n.node_name == 'talker'][0]
        assert entry.node_namespace == '/'
        assert writer[0].key.bytes in [bytes(g.data) for g in entry.writer_gid_seq]
        talker_participant = [p for p in parts.read(N=1000) if p.key.bytes == bytes(infos[-1].gid.data)]
        assert talker_participant, 'ros_discovery_info gid is not a participant GUID'
        assert talker_participant[0].qos[Policy.Userdata].data == b'enclave=/;'
    finally:
        stop(talker, signal.SIGTERM, timeout=10)


# ---------------------------------------------------------------- QoS behaves as in ROS 2


def test_best_effort_publisher_does_not_feed_reliable_subscription():
    a, b = node('qos_pub'), node('qos_sub')
    try:
        reliable_got, best_effort_got = [], []
        b.create_subscription(String, '/qos_be', lambda m: reliable_got.append(m), QoS.STREAM)
        b.create_subscription(String, '/qos_be', lambda m: best_effort_got.append(m), QoS.SENSOR_DATA)
        pub = a.create_publisher(String, '/qos_be', QoS.SENSOR_DATA)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and len(best_effort_got) < 5:
            pub.publish(String(data='x'))
            spin_until([a, b], lambda: False, 0.02)
        assert len(best_effort_got) >= 5
        assert reliable_got == []
        assert pub.get_subscription_count() == 1  # only the best-effort reader matched
    finally:
        a.shutdown(), b.shutdown()


def test_reliable_publisher_feeds_best_effort_subscription():
    a, b = node('qos_pub2'), node('qos_sub2')
    try:
        got = []
        b.create_subscription(String, '/qos_rel', lambda m: got.append(m), QoS.SENSOR_DATA)
        pub = a.create_publisher(String, '/qos_rel', QoS.STREAM)
        assert spin_until([a, b], lambda: pub.get_subscription_count() == 1, 5)
        pub.publish(String(data='y'))
        assert spin_until([b], lambda: len(got) == 1, 5)
    finally:
        a.shutdown(), b.shutdown()


def test_transient_local_delivers_to_late_joiner_volatile_does_not():
    a = node('latched_pub')
    plan = a.create_publisher(String, '/plan_topic', QoS.PLAN)
    stream = a.create_publisher(String, '/stream_topic', QoS.STREAM)
    plan.publish(String(data='plan 1'))
    plan.publish(String(data='plan 2'))  # keep-last 1: only this one is kept
    stream.publish(String(data='gone'))
    b = node('late_joiner')
    try:
        got_plan, got_stream = [], []
        b.create_subscription(String, '/plan_topic', lambda m: got_plan.append(m.data), QoS.PLAN)
        b.create_subscription(String, '/stream_topic', lambda m: got_stream.append(m.data), QoS.STREAM)
        spin_until([b], lambda: bool(got_plan), 5)
        spin_until([b], lambda: False, 0.3)
        assert got_plan == ['plan 2']
        assert got_stream == []
    finally:
        a.shutdown(), b.shutdown()


def test_volatile_subscription_does_not_get_transient_local_history():
    a = node('latched_pub3')
    plan = a.create_publisher(String, '/plan_topic3', QoS.PLAN)
    plan.publish(String(data='old'))
    b = node('late_volatile')
    try:
        got = []
        b.create_subscription(String, '/plan_topic3', lambda m: got.append(m.data), QoS.COMMAND)
        assert spin_until([a, b], lambda: plan.get_subscription_count() == 1, 5)
        spin_until([b], lambda: False, 0.3)
        assert got == []  # volatile readers get only new data
        plan.publish(String(data='new'))
        assert spin_until([b], lambda: got == ['new'], 5)
    finally:
        a.shutdown(), b.shutdown()


# ---------------------------------------------------------------- node API


def test_parameter_rejection_reaches_the_caller():
    tr = node('param_node', gain=4.0)
    try:
        assert tr.declare_parameter('gain', 1.0) == 4.0
        tr.add_on_set_parameters_callback(
            lambda c: SetParametersResult(False, 'gain must be in (0, 10]') if not 0 < c.get('gain', 1) <= 10 else True)
        result = tr.set_parameters({'gain': 50.0})
        assert result.successful is False and result.reason == 'gain must be in (0, 10]'
        assert tr.get_parameter('gain') == 4.0
        assert tr.set_parameters({'gain': 5.0}).successful and tr.get_parameter('gain') == 5.0
        assert tr.get_parameter('use_sim_time') is False
    finally:
        tr.shutdown()


def test_raising_callback_is_logged_and_node_keeps_running(capfd):
    a, b = node('raiser_pub'), node('raiser')
    try:
        got = []

        def bad(msg):
            got.append(msg.data)
            raise RuntimeError('boom in callback')
        b.create_subscription(String, '/raise', bad, QoS.STREAM)
        pub = a.create_publisher(String, '/raise', QoS.STREAM)
        assert spin_until([a, b], lambda: pub.get_subscription_count() == 1, 5)
        for i in range(3):
            pub.publish(String(data=str(i)))
        assert spin_until([b], lambda: len(got) == 3, 5)
        err = capfd.readouterr().err
        assert err.count('RuntimeError: boom in callback') == 3 and 'Traceback' in err
        assert b.ok()
    finally:
        a.shutdown(), b.shutdown()


def test_sample_that_does_not_decode_is_logged_and_dropped(capfd):
    """A foreign writer (e.g. a C node with a different definition under the same type name) can
    deliver bytes that do not decode; cyclonedds-python refuses to write such bytes itself, so
    the decoder is made to fail for the first sample. The node logs it, drops it, keeps going."""
    a, b = node('malformed_pub'), node('malformed_sub')
    try:
        got = []
        sub = b.create_subscription(String, '/malformed', lambda msg: got.append(msg.data), QoS.STREAM)
        real = sub._deserialize
        calls = []

        def decode(data):
            calls.append(data)
            if len(calls) == 1:
                raise ValueError('buffer too short')
            return real(data)
        sub._deserialize = decode
        pub = a.create_publisher(String, '/malformed', QoS.STREAM)
        assert spin_until([a, b], lambda: pub.get_subscription_count() == 1, 5)
        for i in range(3):
            pub.publish(String(data=str(i)))
        assert spin_until([b], lambda: len(got) == 2, 5), got
        assert got == ['1', '2'] and sub.malformed == 1 and b.ok()
        err = capfd.readouterr().err
        assert 'malformed sample' in err and '/malformed' in err and 'buffer too short' in err
    finally:
        a.shutdown(), b.shutdown()


def test_timers_fire_at_their_period():
    tr = node('timer_node')
    try:
        ticks = []
        timer = tr.create_timer(0.02, lambda: ticks.append(time.monotonic()))
        spin_until([tr], lambda: len(ticks) >= 10, 3)
        assert len(ticks) >= 10
        periods = [b - a for a, b in zip(ticks, ticks[1:])]
        assert 0.015 < sum(periods) / len(periods) < 0.03
        timer.cancel()
        n = len(ticks)
        spin_until([tr], lambda: False, 0.1)
        assert len(ticks) == n
    finally:
        tr.shutdown()


def test_names_namespace_and_remap():
    tr = create_transport('remapped', '/robot', backend='dds', remappings={'in': '/elsewhere'}, domain_id=DOMAIN)
    try:
        assert tr.resolve_topic_name('in') == '/elsewhere'
        assert tr.resolve_topic_name('~/out') == '/robot/remapped/out'
        assert tr.resolve_topic_name('state') == '/robot/state'
        assert tr.fully_qualified_name == '/robot/remapped'
    finally:
        tr.shutdown()


def test_serialized_subscription_and_topic_listing():
    a, b = node('raw_pub'), node('raw_sub')
    try:
        got = []
        b.create_serialized_subscription('sensor_msgs/msg/JointState', '/raw_js', lambda d, i: got.append((d, i)))
        pub = a.create_publisher(JointState, '/raw_js', QoS.STREAM)
        assert spin_until([a, b], lambda: pub.get_subscription_count() == 1, 5)
        msg = JointState(name=['j1'], position=[0.5], velocity=[], effort=[])
        before = time.time_ns()
        pub.publish(msg)
        assert spin_until([b], lambda: len(got) == 1, 5)
        data, info = got[0]
        assert JointState.deserialize(data) == msg
        assert before <= info.receive_time_ns <= time.time_ns() and info.source_time_ns >= before - 10**9
        # publish_serialized sends bytes unchanged
        plain = []
        b.create_subscription(JointState, '/raw_js2', lambda m: plain.append(m))
        pub2 = a.create_publisher(JointState, '/raw_js2', QoS.STREAM)
        assert spin_until([a, b], lambda: pub2.get_subscription_count() == 1, 5)
        pub2.publish_serialized(data)
        assert spin_until([b], lambda: len(plain) == 1, 5) and plain[0] == msg
        topics = {ti.name: ti.types for ti in b.get_topic_names_and_types()}
        assert topics.get('/raw_js') == ('sensor_msgs/msg/JointState',)
        a.create_publisher(JointState, '/raw_js', QoS.PLAN)
        assert spin_until([b], lambda: len(b.get_publishers_qos('/raw_js')) == 2, 5)
        assert sorted(b.get_publishers_qos('/raw_js'), key=lambda q: q.depth) == [QoS.PLAN, QoS.STREAM.for_writer()]
    finally:
        a.shutdown(), b.shutdown()


def test_sim_time_follows_clock():
    from vsa_cubebot_control.transport.messages import Clock, Time
    clock_node = node('clock_src')
    sim = node('sim_user', use_sim_time='true')
    try:
        assert sim.use_sim_time and sim.now_ns() == 0
        pub = clock_node.create_publisher(Clock, '/clock', QoS.CLOCK)
        assert spin_until([sim], lambda: pub.get_subscription_count() == 1, 5)
        pub.publish(Clock(clock=Time(sec=12, nanosec=5)))
        assert spin_until([sim], lambda: sim.now_ns() == 12_000_000_005, 5)
        assert sim.now_msg() == Time(sec=12, nanosec=5)
    finally:
        clock_node.shutdown(), sim.shutdown()


def test_shutdown_deletes_entities_and_leaves_the_graph():
    a, b = node('stays'), node('leaves')
    try:
        pub = a.create_publisher(String, '/leaving', QoS.STREAM)
        b.create_subscription(String, '/leaving', lambda m: None, QoS.STREAM)
        assert spin_until([a, b], lambda: pub.get_subscription_count() == 1, 5)
        b.shutdown()
        assert spin_until([a], lambda: pub.get_subscription_count() == 0, 5)
        assert not b.ok()
    finally:
        a.shutdown(), b.shutdown()


# ---------------------------------------------------------------- parameter services over DDS


# The client's own request / response structs: the rmw_cyclonedds header is written out here, not
# taken from transport.param_services. The rcl_interfaces messages inside them are the package's
# mirrors (checked against the rosbags typestore in test_transport_messages).
@dataclass
class RawSetRequest(IdlStruct, typename='rcl_interfaces::srv::dds_::SetParameters_Request_'):
    guid: t.uint64 = 0  # rmw_cyclonedds request header
    seq: t.int64 = 0
    parameters: t.sequence[Parameter] = field(default_factory=list)


@dataclass
class RawSetResponse(IdlStruct, typename='rcl_interfaces::srv::dds_::SetParameters_Response_'):
    guid: t.uint64 = 0
    seq: t.int64 = 0
    results: t.sequence[SetParametersResultMsg] = field(default_factory=list)


@dataclass
class RawGetRequest(IdlStruct, typename='rcl_interfaces::srv::dds_::GetParameters_Request_'):
    guid: t.uint64 = 0
    seq: t.int64 = 0
    names: t.sequence[str] = field(default_factory=list)


@dataclass
class RawGetResponse(IdlStruct, typename='rcl_interfaces::srv::dds_::GetParameters_Response_'):
    guid: t.uint64 = 0
    seq: t.int64 = 0
    values: t.sequence[ParameterValue] = field(default_factory=list)


@pytest.mark.slow
def test_parameter_services_over_dds_reach_on_set_callback():
    """A client following rmw_cyclonedds' service rules (rq/ rr/ topics, 16-byte request header)
    sets a parameter of a dds node: a rejection comes back with the validator's reason."""
    import threading
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    tr = create_transport('param_srv', '/cfg', backend='dds', parameter_overrides=['gain:=2.0'], domain_id=DOMAIN)
    tr.declare_parameter('gain', 1.0)
    tr.add_on_set_parameters_callback(lambda c: (False, 'gain must stay below 10') if c.get('gain', 0) >= 10
                                      else (True, ''))
    spinner = threading.Thread(target=tr.spin, daemon=True)
    spinner.start()
    try:
        dp = DomainParticipant(DOMAIN)
        qos = Qos(Policy.Reliability.Reliable(10**9), Policy.History.KeepLast(10))
        set_w = DataWriter(dp, Topic(dp, 'rq/cfg/param_srv/set_parametersRequest', RawSetRequest), qos=qos)
        set_r = DataReader(dp, Topic(dp, 'rr/cfg/param_srv/set_parametersReply', RawSetResponse), qos=qos)
        get_w = DataWriter(dp, Topic(dp, 'rq/cfg/param_srv/get_parametersRequest', RawGetRequest), qos=qos)
        get_r = DataReader(dp, Topic(dp, 'rr/cfg/param_srv/get_parametersReply', RawGetResponse), qos=qos)

        def call(writer, reader, request, timeout=10):
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and not (writer.get_matched_subscriptions()
                                                       and reader.get_matched_publications()):
                time.sleep(0.02)
            writer.write(request)
            while time.monotonic() < deadline:
                for reply in reader.take(N=10):
                    if (reply.guid, reply.seq) == (request.guid, request.seq):
                        return reply
                time.sleep(0.02)
            raise AssertionError('no reply')

        def double(name, v):
            return Parameter(name=name, value=ParameterValue(type=3, double_value=v))

        reply = call(set_w, set_r, RawSetRequest(guid=77, seq=1, parameters=[double('gain', 50.0)]))
        assert [(r.successful, r.reason) for r in reply.results] == [(False, 'gain must stay below 10')]
        got = call(get_w, get_r, RawGetRequest(guid=77, seq=2, names=['gain', 'missing']))
        assert (got.values[0].type, got.values[0].double_value) == (3, 2.0)  # unchanged
        assert got.values[1].type == 0  # NOT_SET
        reply = call(set_w, set_r, RawSetRequest(guid=77, seq=3, parameters=[double('gain', 5.0)]))
        assert reply.results[0].successful and tr.get_parameter('gain') == 5.0
        wrong = call(set_w, set_r, RawSetRequest(guid=77, seq=4, parameters=[
            Parameter(name='gain', value=ParameterValue(type=4, string_value='high'))]))
        assert not wrong.results[0].successful and 'double' in wrong.results[0].reason
    finally:
        tr.shutdown()
        spinner.join(5)
    assert not spinner.is_alive()


def test_timers_follow_sim_time():
    from vsa_cubebot_control.transport.messages import Clock, Time
    src = node('clock_src2')
    sim = node('sim_timer', use_sim_time='true')
    try:
        ticks = []
        sim.create_timer(1.0, lambda: ticks.append(sim.now_ns()))  # 1 s of *sim* time
        pub = src.create_publisher(Clock, '/clock', QoS.CLOCK)
        assert spin_until([sim], lambda: pub.get_subscription_count() == 1, 5)
        spin_until([sim], lambda: False, 0.2)
        assert ticks == []  # no sim time yet: wall time does not drive the timer
        for k in range(1, 8):  # 0.5 s sim steps
            pub.publish(Clock(clock=Time(sec=k // 2, nanosec=(k % 2) * 500_000_000)))
            spin_until([sim], lambda: sim.now_ns() == k * 500_000_000, 2)
        assert ticks == [1_000_000_000, 2_000_000_000, 3_000_000_000]
    finally:
        src.shutdown(), sim.shutdown()


def test_loopback_config_is_the_default_and_user_choice_wins(env, tmp_path):
    import xml.etree.ElementTree as ET
    code = ('import os; from vsa_cubebot_control.transport import create_transport; '
            'tr = create_transport("cfg_probe", backend="dds"); print(os.environ["CYCLONEDDS_URI"]); tr.shutdown()')
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    uri = out.stdout.strip().splitlines()[-1]
    assert uri.startswith('file://') and uri.endswith('config/cyclonedds_loopback.xml')
    root = ET.parse(uri[len('file://'):]).getroot()
    ns = {'c': 'https://cdds.io/config'}
    assert [e.get('address') for e in root.iterfind('.//c:NetworkInterface', ns)] == ['127.0.0.1']
    assert root.find('.//c:AllowMulticast', ns).text.strip() == 'false'
    assert [e.get('address') for e in root.iterfind('.//c:Peer', ns)] == ['127.0.0.1']
    mine = tmp_path / 'mine.xml'
    mine.write_text(open(uri[len('file://'):]).read())
    out = subprocess.run([sys.executable, '-c', code], env=dict(env, CYCLONEDDS_URI=f'file://{mine}'),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == f'file://{mine}'


def test_bad_cyclone_config_is_a_config_error(env, tmp_path):
    bad = tmp_path / 'bad.xml'
    bad.write_text('<CycloneDDS xmlns="https://cdds.io/config"><Nonsense/></CycloneDDS>')
    code = 'from vsa_cubebot_control.transport import create_transport; create_transport("bad_cfg", backend="dds")'
    out = subprocess.run([sys.executable, '-c', code], env=dict(env, CYCLONEDDS_URI=f'file://{bad}'),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode != 0 and 'ConfigError' in out.stderr and 'CYCLONEDDS_URI' in out.stderr


@pytest.mark.slow
def test_node_list_sees_other_processes_and_forgets_them(env):
    me = node('lister', '/tools')
    talker = spawn(env, 'talker')
    try:
        assert spin_until([me], lambda: ('talker', '/') in me.get_node_names_and_namespaces(), 15)
        assert ('lister', '/tools') in me.get_node_names_and_namespaces()
    finally:
        code, _, err = stop(talker, signal.SIGINT, timeout=10)
    assert code == 0, err
    # the talker's participant is gone: its nodes leave the list
    assert spin_until([me], lambda: ('talker', '/') not in me.get_node_names_and_namespaces(), 15)
    me.shutdown()


def test_own_decoder_subscription_delivers_its_result_and_counts_what_it_raises(capfd):
    """``create_subscription(..., decode=f)``: the callback gets f(bytes) (here fixed_cdr's JointState
    arrays); a sample f raises for is dropped, counted in ``malformed_samples`` and logged by topic."""
    a, b = node('decode_pub'), node('decode_sub')
    try:
        check_decoder_subscription(a, b, '/decoded_states', bad_sample=2)
        err = capfd.readouterr().err
        assert 'malformed sample' in err and '/decoded_states' in err and 'not the layout we expect' in err
    finally:
        a.shutdown(), b.shutdown()


def test_timer_reset_restarts_the_period_and_reactivates():
    """A watchdog re-armed by every arrival (reset each ~10 ms, period 200 ms) never fires; once the
    arrivals stop it fires one period later; reset re-activates a cancelled timer (as rclpy)."""
    tr = node('reset_node')
    try:
        timer, ticks = check_timer_reset(tr)
        timer.cancel()
        n = len(ticks)
        spin_until([tr], lambda: False, 0.3)
        assert len(ticks) == n
        timer.reset()
        assert spin_until([tr], lambda: len(ticks) > n, 2)
    finally:
        tr.shutdown()


def test_topic_readers_are_dispatched_before_service_readers():
    """A node's parameter services are created first; its streams (the 1 kHz joint states) still
    come first in each wake-up's dispatch."""
    tr = node('order_node')
    try:
        tr.create_subscription(String, '/first_topic', lambda m: None, QoS.STREAM)
        tr.create_service('rosbag2_interfaces/srv/Pause', '~/pause_for_order', lambda req: None)
        tr.create_subscription(String, '/second_topic', lambda m: None, QoS.STREAM)
        kinds = [s.serves_requests for s in tr._subs]
        topics = [s.topic for s in tr._subs if not s.serves_requests]
        assert kinds == sorted(kinds) and kinds.count(True) >= 7     # 6 parameter services + ours
        assert topics == ['/first_topic', '/second_topic']
    finally:
        tr.shutdown()


def test_a_wake_up_takes_only_from_the_readers_that_have_samples():
    """spin_once dispatches the readers whose condition triggered (dds_waitset_wait names them), in
    dispatch order; the idle ones (here a dozen service readers and a quiet topic) are not taken
    from. Every sample still arrives, and a wake() or a new reader attached later is seen."""
    rx, tx = node('trig_rx'), node('trig_tx')
    try:
        got = []
        rx.create_subscription(String, '/trig_busy', lambda m: got.append(('busy', m.data)), QoS.STREAM)
        rx.create_subscription(String, '/trig_quiet', lambda m: got.append(('quiet', m.data)), QoS.STREAM)
        looked = {}
        for sub in rx._subs:
            def counted(sub=sub, inner=sub.dispatch):
                looked[sub.topic] = looked.get(sub.topic, 0) + 1
                return inner()
            sub.dispatch = counted
        pub = tx.create_publisher(String, '/trig_busy', QoS.STREAM)
        assert spin_until([rx, tx], lambda: pub.get_subscription_count() == 1, 10)
        looked.clear()
        for i in range(5):                                           # (within the reader's depth)
            pub.publish(String(data=str(i)))
        assert spin_until([rx], lambda: len(got) == 5, 10)
        assert got == [('busy', str(i)) for i in range(5)]
        assert set(looked) == {'/trig_busy'}, looked                 # no take on an idle reader
        assert len(rx._subs) >= 8                                    # 6 parameter services + 2 topics
        late = []                                                    # attached after the first waits
        rx.create_subscription(String, '/trig_late', lambda m: late.append(m.data), QoS.STREAM)
        pub2 = tx.create_publisher(String, '/trig_late', QoS.STREAM)
        assert spin_until([rx, tx], lambda: pub2.get_subscription_count() == 1, 10)
        pub2.publish(String(data='late'))
        assert spin_until([rx], lambda: late == ['late'], 10)
        rx.wake()                                                    # the guard: returns at once, taken
        t0 = time.monotonic()
        rx.spin_once(5.0)
        rx.spin_once(0.2)                                            # (taken: this one waits its timeout)
        assert time.monotonic() - t0 < 2.0
    finally:
        rx.shutdown(), tx.shutdown()


def test_discovered_writers_follow_writers_that_come_go_and_change():
    """get_topic_names_and_types / get_publishers_qos read only unread discovery samples into a
    cache: a writer that is destroyed, re-created with other QoS, or whose process shuts down
    shows at once as it is now (not as it was first seen)."""
    a, b = node('disc_a'), node('disc_b')
    try:
        def topics():
            return {ti.name for ti in a.get_topic_names_and_types()}
        assert '/disc_probe' not in topics()
        pub = b.create_publisher(String, '/disc_probe', QoS.STREAM)
        assert spin_until([a], lambda: '/disc_probe' in topics(), 5)
        assert a.get_publishers_qos('/disc_probe') == [QoS.STREAM.for_writer()]
        assert a.get_publishers_qos('/disc_probe') == [QoS.STREAM.for_writer()]   # read again: still there
        b.destroy(pub)
        assert spin_until([a], lambda: '/disc_probe' not in topics(), 5) and a.get_publishers_qos('/disc_probe') == []
        b.create_publisher(String, '/disc_probe', QoS.PLAN)
        b.create_publisher(String, '/disc_probe_2', QoS.STREAM)
        assert spin_until([a], lambda: a.get_publishers_qos('/disc_probe') == [QoS.PLAN], 5)
        b.shutdown()
        assert spin_until([a], lambda: not topics() & {'/disc_probe', '/disc_probe_2'}, 5)
    finally:
        a.shutdown(), b.shutdown()
