"""Recorder and replay as real processes over the dds transport (isolated ROS_DOMAIN_ID)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bag_recording import sigkilled_recording
from vsa_cubebot_control.bags.reader import BagReader
from vsa_cubebot_control.bags.writer import repair, write_bag
from vsa_cubebot_control.transport import QoS
from vsa_cubebot_control.transport import messages as m
from proc_util import fresh_domain

pytestmark = [pytest.mark.integration, pytest.mark.slow,
              pytest.mark.filterwarnings("ignore::DeprecationWarning")]
HERE = Path(__file__).resolve().parent
PEER = str(HERE / 'bags_peer.py')


@pytest.fixture(scope='module')
def env():
    e = dict(os.environ)
    e['ROS_DOMAIN_ID'] = str(fresh_domain())
    e['VSA_CUBEBOT_TRANSPORT'] = 'dds'
    e['PYTHONPATH'] = str(HERE.parent) + os.pathsep + e.get('PYTHONPATH', '')
    return e


def _start(env, *args):
    return subprocess.Popen([sys.executable, *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _cli(env, *args):
    return _start(env, '-m', 'vsa_cubebot_control.cli', *map(str, args))


def _wait_line(proc, prefix, timeout=30.0, stream='stdout'):
    deadline = time.monotonic() + timeout
    pipe = getattr(proc, stream)
    while time.monotonic() < deadline:
        line = pipe.readline()
        if not line:
            if proc.poll() is not None:
                break
            continue
        if prefix in line:
            return line
    raise AssertionError(f'no line {prefix!r} from {proc.args}')


def _positions(path):
    reader = BagReader(path)
    values = [reader.decode(msg).position[0] for msg in reader.messages(topics=['/joint_states'])]
    return values, reader


def test_record_sigint_gives_a_complete_bag(env, tmp_path):
    out = tmp_path / 'rec.mcap'
    rec = _cli(env, 'record', '-o', out, '--quiet')
    _wait_line(rec, 'writing', stream='stderr')
    pub = _start(env, PEER, 'publish', '3000', '2000', '--wait-subs', '1', '--linger', '0.5')
    assert _wait_line(pub, 'PUBLISHED')
    pub.wait(timeout=30)
    time.sleep(1.0)
    rec.send_signal(signal.SIGINT)
    _, err = rec.communicate(timeout=30)
    assert rec.returncode == 0, err
    assert out.is_file() and not Path(str(out) + '.part').exists()
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([out], default_typestore=ts) as reader:
        js = [reader.deserialize(raw, c.msgtype).position[0] for c, _, raw in reader.messages()
              if c.topic == '/joint_states']
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert js == [float(i) for i in range(3000)]
    assert qos['/circle/desired_path'][0].durability.name == 'TRANSIENT_LOCAL'
    from mcap_ros2.reader import read_ros2_messages
    decoded = list(read_ros2_messages(str(out)))
    assert sum(d.channel.topic == '/joint_states' for d in decoded) == 3000
    assert sum(d.channel.topic == '/circle/desired_path' for d in decoded) == 1
    assert 'recorded 3001 messages' in err


def test_sigkill_leaves_completed_chunks_readable(env, tmp_path):
    out = tmp_path / 'killed.mcap'
    part = sigkilled_recording(env, out, 8192)
    assert part.is_file() and not out.exists()
    values, reader = _positions(part)
    assert 100 < len(values) < 4000
    assert values == [float(i) for i in range(len(values))]  # a prefix without gaps
    assert reader.report.truncated
    fixed = repair(part, tmp_path / 'fixed.mcap')
    from rosbags.highlevel import AnyReader
    with AnyReader([fixed]) as ar:
        assert sum(1 for _ in ar.messages()) == len(values)


def test_sigkill_after_idle_loses_nothing(env, tmp_path):
    """Chunks are closed by time too: once the open chunk is older than the interval, a kill loses nothing."""
    out = tmp_path / 'idle.mcap'
    rec = _cli(env, 'record', '-o', out, '/joint_states', '--quiet', '--chunk-interval', '0.3')
    _wait_line(rec, 'writing', stream='stderr')
    pub = _start(env, PEER, 'publish', '1500', '1000', '--wait-subs', '1', '--linger', '0.2')
    _wait_line(pub, 'PUBLISHED')
    pub.wait(timeout=30)
    time.sleep(1.5)
    rec.send_signal(signal.SIGKILL)
    rec.wait(timeout=10)
    values, _ = _positions(Path(str(out) + '.part'))
    assert values == [float(i) for i in range(1500)]


def _joint_bag(path, n=2000, period_ns=1_000_000):
    names = [f'joint{i}' for i in range(1, 8)]
    recs = [('/circle/desired_path', m.Path(header=m.Header(frame_id='base_link')), 5_000_000_000)]
    for i in range(n):
        recs.append(('/joint_states', m.JointState(header=m.Header(stamp=m.Time(sec=5, nanosec=i)), name=names,
                                                   position=[float(i)] + [0.0] * 6), 5_000_000_000 + 1000 + i * period_ns))
    return write_bag(path, recs, qos={'/circle/desired_path': QoS.PLAN, '/joint_states': QoS.STREAM})


def _listen(env, tmp_path, count, timeout, *topics):
    out = tmp_path / f'listen_{len(list(tmp_path.iterdir()))}.json'
    proc = _start(env, PEER, 'listen', str(out), str(count), str(timeout), *topics)
    _wait_line(proc, 'READY')
    time.sleep(0.5)
    return proc, out


def test_replay_to_a_subscriber_keeps_count_order_timing_and_clock(env, tmp_path):
    bag = _joint_bag(tmp_path / 'play.mcap')
    listener, out = _listen(env, tmp_path, 2001, 40, '/joint_states', '/circle/desired_path', '/clock')
    play = _cli(env, 'replay', bag, '--clock', '200', '--delay', '1.0')
    _, err = play.communicate(timeout=60)
    assert play.returncode == 0, err
    assert '[RUNNING] bag time 5.' in err
    listener.communicate(timeout=60)
    got = json.loads(out.read_text())
    js = [g for g in got if g[0] == '/joint_states']
    assert [g[2] for g in js] == [float(i) for i in range(2000)]
    assert sum(g[0] == '/circle/desired_path' for g in got) == 1
    clock = [g[2] for g in got if g[0] == '/clock']
    assert len(clock) > 100 and clock == sorted(clock)
    assert 5.0 <= clock[0] and clock[-1] <= 5.0 + 2.0 + 0.01
    sent = np.array([g[3] for g in js], dtype=np.int64)  # DDS source timestamps: when replay wrote
    span = (sent[-1] - sent[0]) * 1e-9
    assert span == pytest.approx(1.999, abs=0.1)  # recorded span 1.999 s, not faster, not slower
    # on the absolute schedule: each message near its recorded offset (loose: shared, loaded CI
    # machines deschedule processes; the benchmark measures the precision)
    drift = (sent - sent[0]) * 1e-9 - np.arange(2000) * 1e-3
    assert np.percentile(np.abs(drift), 90) < 0.03


def test_replay_rate_window_and_rosbag2_folder(env, tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    folder = tmp_path / 'ros2_bag'
    JS, H, T = ts.types['sensor_msgs/msg/JointState'], ts.types['std_msgs/msg/Header'], ts.types['builtin_interfaces/msg/Time']
    with Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection('/joint_states', 'sensor_msgs/msg/JointState', typestore=ts)
        for i in range(2000):
            msg = JS(header=H(stamp=T(sec=0, nanosec=i), frame_id=''), name=['a'], position=np.array([float(i)]),
                     velocity=np.zeros(1), effort=np.zeros(1))
            w.write(conn, 10**9 + i * 10**6, ts.serialize_cdr(msg, conn.msgtype))
    listener, out = _listen(env, tmp_path, 1001, 30, '/joint_states')
    start = time.monotonic()
    play = _cli(env, 'replay', folder, '--rate', '2', '--start', '0.5', '--end', '1.5', '--delay', '0.5', '--quiet')
    _, err = play.communicate(timeout=60)
    assert play.returncode == 0, err
    listener.communicate(timeout=60)
    got = json.loads(out.read_text())
    values = [g[2] for g in got]
    assert values == [float(i) for i in range(500, 1501)]
    sent = np.array([g[3] for g in got])
    assert (sent[-1] - sent[0]) * 1e-9 == pytest.approx(0.5, abs=0.05)  # 1 s of bag at rate 2
    assert time.monotonic() - start < 30


def test_replayer_loop_stop_and_unknown_topics(tmp_path, monkeypatch, env):
    """In-process: --loop replays again until stopped; unknown types are listed and skipped."""
    import threading
    from vsa_cubebot_control.bags.replay import Replayer
    from vsa_cubebot_control.bags.writer import McapBagWriter
    from vsa_cubebot_control.transport import create_transport
    monkeypatch.setenv('ROS_DOMAIN_ID', env['ROS_DOMAIN_ID'])
    bag = tmp_path / 'loop.mcap'
    with McapBagWriter(bag) as w:
        ros = 'std_msgs/msg/Bool'
        w.add_topic('/flag', ros, m.schema_text(ros))
        w.add_topic('/custom', 'my_pkg/msg/Thing', 'int32 value\n')
        for k in range(50):
            w.write('/flag', m.serialize(m.Bool(data=bool(k % 2))), 10**9 + k * 2_000_000)
            w.write('/custom', b'\x00\x01\x00\x00\x07\x00\x00\x00', 10**9 + k * 2_000_000 + 1)
    transport = create_transport('bags_test_player', backend='dds')
    try:
        player = Replayer(transport, BagReader(bag), loop=True, delay_s=0.0, clock_hz=500)
        assert player.stats.skipped_topics == ['/custom']
        assert player.duration_s == pytest.approx(0.098)

        def stopper():
            while player.stats.loops < 3:
                time.sleep(0.01)
            player.stop()
        threading.Thread(target=stopper, daemon=True).start()
        stats = player.run()
    finally:
        transport.shutdown()
    assert stats.loops >= 3 and stats.published >= 150
    assert stats.clock_published >= 3 * 0.098 * 500 * 0.8
    with pytest.raises(Exception, match='topics in the bag'):
        Replayer(None, BagReader(bag), topics=['/nope'])


def test_replay_qos_comes_from_the_bag(tmp_path, monkeypatch, env):
    from vsa_cubebot_control.bags.replay import Replayer
    from vsa_cubebot_control.transport import create_transport
    monkeypatch.setenv('ROS_DOMAIN_ID', env['ROS_DOMAIN_ID'])
    bag = write_bag(tmp_path / 'qos.mcap', [
        ('/circle/desired_path', m.Path(), 10), ('/joint_states', m.JointState(), 20),
        ('/vsa_cube_sim/in_contact', m.Bool(), 30), ('/clock', m.Clock(), 40)],
        qos={'/circle/desired_path': QoS.PLAN, '/vsa_cube_sim/in_contact': QoS.SENSOR_DATA})
    transport = create_transport('bags_test_qos', backend='dds')
    try:
        player = Replayer(transport, BagReader(bag), delay_s=0.0)
        got = {t: (p.qos.reliability, p.qos.durability, p.qos.depth) for t, p in player.publishers.items()}
        with_clock = Replayer(transport, BagReader(bag), delay_s=0.0, clock_hz=40)
        assert '/clock' in player.publishers and '/clock' not in with_clock.publishers
        assert with_clock.clock_pub is not None
    finally:
        transport.shutdown()
    got.pop('/clock')
    assert got == {'/circle/desired_path': ('reliable', 'transient_local', 1),
                   '/joint_states': ('reliable', 'volatile', 10),
                   '/vsa_cube_sim/in_contact': ('best_effort', 'volatile', 5)}
