"""Replay as ``ros2 bag play``: controls (pause, resume, play-next, rate, seek), start-paused,
remap, topic regexes, QoS override files, keyboard on a real pty, rosbag2_interfaces services on
both transports (real ``ros2 service call``), and an undecodable message skipped and reported."""

import json
import os
import pty
import select
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from vsa_cubebot_control.bags.qos import load_qos_overrides
from vsa_cubebot_control.bags.reader import BagReader
from vsa_cubebot_control.bags.replay import PlaybackControl, Replayer, parse_remaps, select_topics
from vsa_cubebot_control.bags.writer import McapBagWriter, write_bag
from vsa_cubebot_control.errors import InputError
from vsa_cubebot_control.transport import QoS
from vsa_cubebot_control.transport import messages as m

from proc_util import REPO, fresh_domain, make_env
from ros2_util import Ros2Call, on_each, requires_ros2, ros2, ros2_env

pytestmark = pytest.mark.filterwarnings('ignore::DeprecationWarning')
PEER = str(Path(__file__).resolve().parent / 'bags_peer.py')
JS = 'sensor_msgs/msg/JointState'


def _js(k):
    return m.JointState(header=m.Header(stamp=m.Time(sec=k // 200, nanosec=(k % 200) * 5_000_000)),
                        name=['j'], position=[float(k)])


def _bag(path, n=400, period_ns=5_000_000, t0=1_000_000_000, extra=()):
    """/joint_states every ``period_ns`` of log time from ``t0``, position[0] = k."""
    return write_bag(path, [('/joint_states', _js(k), t0 + k * period_ns) for k in range(n)] + list(extra))


class _Pub:
    def __init__(self, topic, qos, log):
        self.topic, self.qos, self.log = topic, qos, log

    def publish_serialized(self, data):
        if data[:4] != b'\x00\x01\x00\x00':
            raise InputError(f'write on {self.topic}', -3, 'DDS return code 0')
        self.log.append((time.monotonic_ns(), self.topic, data))

    def publish(self, msg):
        self.log.append((time.monotonic_ns(), self.topic, m.serialize(msg)))


class FakeTransport:
    """Records what the replayer publishes and when (no middleware: the schedule alone)."""

    def __init__(self):
        self.log, self.publishers = [], {}

    def create_publisher(self, msg_type, topic, qos):
        pub = self.publishers[topic] = _Pub(topic, qos, self.log)
        return pub


def _positions(log):
    return [m.deserialize(JS, d).position[0] for _, topic, d in log if topic != '/clock']


def _run_in_thread(player):
    box = {}
    th = threading.Thread(target=lambda: box.setdefault('stats', player.run()), daemon=True)
    th.start()
    return th, box


def _wait(pred, timeout=20.0):
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, 'condition not reached'
        time.sleep(0.005)


def test_pause_resume_holds_the_bag_clock_and_keeps_the_schedule(tmp_path):
    bag = _bag(tmp_path / 'a.mcap', n=400)          # 2 s at 200 Hz
    fake = FakeTransport()
    player = Replayer(fake, BagReader(bag), delay_s=0.0)
    th, box = _run_in_thread(player)
    _wait(lambda: len(fake.log) >= 100)
    player.control.pause()
    n_paused = len(fake.log)
    time.sleep(0.6)
    assert len(fake.log) <= n_paused + 1            # nothing plays while paused
    player.control.resume()
    th.join(timeout=30)
    stats = box['stats']
    assert _positions(fake.log) == [float(k) for k in range(400)]
    times = np.array([t for t, _, _ in fake.log])
    gaps = np.diff(times) * 1e-9
    k = int(np.argmax(gaps))
    assert gaps[k] >= 0.55                          # the pause, once
    # after resuming, the rest plays at the recorded pace (no catch-up burst): ~ (400-k-1) x 5 ms
    rest = (times[-1] - times[k + 1]) * 1e-9
    assert rest == pytest.approx((400 - k - 2) * 0.005, abs=0.4)   # generous: a loaded machine
    # the pause is a re-anchor, not a timing error: the interval errors exclude it
    assert stats.interval_error_ns.size == 398
    assert np.max(np.abs(stats.interval_error_ns)) < 0.5e9       # the 0.6 s pause is not among them
    assert np.median(np.abs(stats.interval_error_ns)) < 0.02e9


def test_start_paused_play_next_seek_and_rate(tmp_path):
    bag = _bag(tmp_path / 'b.mcap', n=400)
    fake = FakeTransport()
    player = Replayer(fake, BagReader(bag), delay_s=0.0, start_paused=True)
    th, box = _run_in_thread(player)
    time.sleep(0.3)
    assert fake.log == []                           # start paused: nothing until asked
    assert player.control.is_paused()
    assert player.control.play_next(timeout_s=5.0) and player.control.play_next(timeout_s=5.0)
    assert _positions(fake.log) == [0.0, 1.0]       # exactly the next messages, in order
    # seek to the log time of message 300 (bag time), then play it at 4x
    assert player.control.seek(1_000_000_000 + 300 * 5_000_000)
    assert player.control.set_rate(4.0) and player.control.get_rate() == 4.0
    assert not player.control.set_rate(0.0) and not player.control.set_rate(float('nan'))
    start = time.monotonic()
    player.control.resume()
    th.join(timeout=30)
    wall = time.monotonic() - start
    assert _positions(fake.log) == [0.0, 1.0] + [float(k) for k in range(300, 400)]
    assert wall == pytest.approx(99 * 0.005 / 4.0, abs=0.15)   # 0.124 s at rate 4
    assert not player.control.play_next()           # finished: nothing to play


def test_play_next_only_while_paused():
    control = PlaybackControl()
    assert not control.play_next()
    control.toggle_paused()
    assert control.is_paused() and control.play_next()


def test_undecodable_message_is_skipped_counted_and_located(tmp_path):
    path = tmp_path / 'bad.mcap'
    with McapBagWriter(path) as w:
        w.add_topic('/joint_states', JS, m.schema_text(JS), type_hash=m.type_hash(JS))
        for k in range(100):
            w.write('/joint_states', b'\xff\xff' if k == 25 else m.serialize(_js(k)), 1_000_000_000 + k * 1_000_000)
    fake = FakeTransport()
    stats = Replayer(fake, BagReader(path), delay_s=0.0).run()
    assert stats.published == 99 and len(_positions(fake.log)) == 99
    (bad,) = stats.unsent
    assert (bad.index, bad.topic, bad.log_time_ns) == (25, '/joint_states', 1_025_000_000)
    assert bad.offset_s == pytest.approx(0.025)


def test_cli_replay_goes_on_past_an_undecodable_message(tmp_path, run_cli):
    """issue 14 item 5: today one bad message ends the replay with exit 2 and no position."""
    path = tmp_path / 'bad.mcap'
    with McapBagWriter(path) as w:
        w.add_topic('/joint_states', JS, m.schema_text(JS), type_hash=m.type_hash(JS))
        for k in range(100):
            w.write('/joint_states', b'\x00\x01\x00\x00\xff\xff' if k == 25 else m.serialize(_js(k)),
                    1_000_000_000 + k * 1_000_000)
    env = {'ROS_DOMAIN_ID': str(fresh_domain()), 'VSA_CUBEBOT_TRANSPORT': 'dds'}
    res = run_cli('replay', path, '--delay', '0.1', '--quiet', '--disable-keyboard-controls', env=env)
    assert res.returncode == 0, res.stderr
    assert 'replayed 99 messages' in res.stderr
    assert '#25 /joint_states at 0.025000 s from the start' in res.stderr


def test_remap_qos_overrides_and_topic_regexes(tmp_path):
    bag = write_bag(tmp_path / 'c.mcap', [('/joint_states', _js(0), 1000), ('/vsa_cube_sim/in_contact', m.Bool(data=True), 2000),
                                          ('/vsa_cube_sim/pen_tip', m.PointStamped(), 3000)])
    qos_file = tmp_path / 'qos.yaml'
    qos_file.write_text('/joint_states:\n  history: keep_last\n  depth: 3\n  reliability: best_effort\n'
                        '  durability: transient_local\n  deadline:\n    sec: 0\n    nsec: 0\n')
    fake = FakeTransport()
    player = Replayer(fake, BagReader(bag), delay_s=0.0, topics=['/joint_states', '/vsa_cube_sim/.*_tip'],
                      remap=parse_remaps(['/joint_states:=/old/joint_states']),
                      qos_overrides=load_qos_overrides(qos_file))
    player.run()
    assert set(fake.publishers) == {'/old/joint_states', '/vsa_cube_sim/pen_tip'}
    assert fake.publishers['/old/joint_states'].qos == QoS('best_effort', 'transient_local', 'keep_last', 3)
    assert fake.publishers['/vsa_cube_sim/pen_tip'].qos == QoS.STREAM  # recorded (default) QoS
    assert select_topics(['/a/x', '/a/y', '/b'], ['/a/.*']) == ['/a/x', '/a/y']
    with pytest.raises(InputError, match='regex matching'):
        select_topics(['/a/x'], ['/nothing.*'])
    with pytest.raises(InputError, match='FROM:=TO'):
        parse_remaps(['/a=/b'])


@pytest.mark.parametrize('text, words', [
    ('/t:\n  reliability: sometimes\n', ['reliability', 'sometimes']),
    ('/t:\n  depth: -1\n', ['depth', '-1']),
    ('/t:\n  colour: red\n', ['colour']),
    ('- a\n- b\n', ['mapping']),
    ('/t: [', ['YAML']),
])
def test_bad_qos_override_files_are_one_line_errors(tmp_path, run_cli, text, words):
    bag = _bag(tmp_path / 'd.mcap', n=5)
    bad = tmp_path / 'qos.yaml'
    bad.write_text(text)
    res = run_cli('replay', bag, '--qos-profile-overrides-path', bad, env={'VSA_CUBEBOT_TRANSPORT': 'dds'})
    assert res.returncode == 2 and 'Traceback' not in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    for word in words:
        assert word in res.stderr


def _listener(env, out, count, topic='/joint_states'):
    proc = subprocess.Popen([sys.executable, PEER, 'listen', str(out), str(count), '90', topic], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert 'READY' in proc.stdout.readline()
    return proc


class _PtyReader:
    """Reads a pty master until a text appears; what follows that text stays for the next call
    (two status lines often arrive in one read)."""

    def __init__(self, fd):
        self.fd, self.buf = fd, b''

    def until(self, needle, timeout=60.0):
        deadline = time.monotonic() + timeout
        key = needle.encode()
        while key not in self.buf:
            left = deadline - time.monotonic()
            assert left > 0, f'no {needle!r} in {self.buf.decode(errors="replace")!r}'
            ready, _, _ = select.select([self.fd], [], [], min(left, 0.5))
            if ready:
                try:
                    chunk = os.read(self.fd, 4096)
                except OSError:
                    break
                if not chunk:
                    break
                self.buf += chunk
        end = self.buf.find(key)
        assert end >= 0, f'no {needle!r} in {self.buf.decode(errors="replace")!r} (pty closed)'
        end += len(key)
        seen, self.buf = self.buf[:end], self.buf[end:]
        return seen.decode(errors='replace')


def test_keyboard_controls_on_a_real_pty(tmp_path):
    """space pauses/resumes, right arrow plays the next message, up/down change the rate."""
    bag = _bag(tmp_path / 'k.mcap', n=50)
    env = make_env(fresh_domain())
    env['VSA_CUBEBOT_TRANSPORT'] = 'dds'
    out = tmp_path / 'got.json'
    listener = _listener(env, out, 50)
    master, slave = pty.openpty()
    player = subprocess.Popen([sys.executable, '-m', 'vsa_cubebot_control.cli', 'replay', str(bag), '--start-paused',
                               '--delay', '1.0'], stdin=slave, stdout=slave, stderr=slave, env=env,
                              cwd=REPO, close_fds=True)
    os.close(slave)
    pty_out = _PtyReader(master)
    try:
        pty_out.until('keys: space')
        pty_out.until('paused (space')
        time.sleep(1.5)  # past the discovery delay: the player is in its paused loop
        os.write(master, b'\x1b[C')
        pty_out.until('next message')
        os.write(master, b'\x1b[C')
        pty_out.until('next message')
        os.write(master, b'\x1b[A')
        pty_out.until('rate 1.1')
        os.write(master, b'\x1b[B\x1b[B')
        pty_out.until('rate 0.909')
        time.sleep(1.0)
        os.write(master, b' ')
        pty_out.until('resumed')
        text = pty_out.until('replayed 50 messages')
        assert player.wait(timeout=30) == 0, text
    finally:
        if player.poll() is None:
            player.kill()
        os.close(master)
    listener.communicate(timeout=60)
    got = json.loads(out.read_text())
    positions = [g[2] for g in got]
    assert positions == [float(k) for k in range(50)]
    receive = np.array([g[1] for g in got]) * 1e-9
    assert receive[2] - receive[1] > 0.9          # the two stepped messages, then the paused second
    assert np.all(np.diff(receive[2:]) < 0.5)     # then the rest at the recorded pace


def _fixture_srv_dir():
    prefix = ros2('pkg', 'prefix', 'rosbag2_interfaces', domain=0).stdout.strip()
    return Path(prefix) / 'share' / 'rosbag2_interfaces' / 'srv'


@requires_ros2
def test_mirrored_service_types_match_the_installed_rosbag2_interfaces():
    from vsa_cubebot_control.transport import services
    # the player's services only: other packages' mirrors (lifecycle_msgs ...) are checked by their own tests
    mirrored = [t for t in services.all_service_types() if t.startswith('rosbag2_interfaces/')]
    assert {t.split('/')[-1] for t in mirrored} >= {'Pause', 'Resume', 'TogglePaused', 'PlayNext', 'SetRate',
                                                     'IsPaused', 'GetRate', 'Seek'}, mirrored
    shown = {t: Ros2Call('interface', 'show', t, domain=0) for t in mirrored}   # side by side: each one starts ros2
    srv_dir = _fixture_srv_dir()   # (ros2 pkg prefix, meanwhile)
    for ros_type in mirrored:
        name = ros_type.split('/')[-1]
        hashes = {h['type_name']: h['hash_string']
                  for h in json.loads((srv_dir / f'{name}.json').read_text())['type_hashes']}
        assert services.service_type(ros_type).type_hash() == hashes[ros_type], ros_type
        for part in ('Request', 'Response', 'Event'):
            assert m.type_hash(f'{ros_type}_{part}') == hashes[f'{ros_type}_{part}'], (ros_type, part)
        text = shown[ros_type].result(timeout=120).stdout
        # top-level lines only (nested types are shown indented below their field)
        fields = [line.split('#')[0].strip() for line in text.splitlines() if not line[:1].isspace()]
        request, _, response = '\n'.join(f for f in fields if f).partition('---')
        assert request.strip() == m.definition(f'{ros_type}_Request').strip(), ros_type
        assert response.strip() == m.definition(f'{ros_type}_Response').strip(), ros_type


def _call_args(service, srv, request='{}'):
    return 'service', 'call', f'/vsa_cubebot_player/{service}', f'rosbag2_interfaces/srv/{srv}', request


def _call(domain, service, srv, request='{}'):
    res = ros2(*_call_args(service, srv, request), domain=domain, timeout=60)
    return res.stdout.split('response:', 1)[-1].strip()


def _calls(domain, *calls):
    """Independent ``ros2 service call``s side by side; their responses in order."""
    started = [Ros2Call(*_call_args(*call), domain=domain) for call in calls]
    return [c.result(timeout=60).stdout.split('response:', 1)[-1].strip() for c in started]


def _services_drive_a_player(tmp_path, transport):
    bag = _bag(tmp_path / 's.mcap', n=2000)   # 10 s at 200 Hz
    # <= 101: above it the ports of ROS 2 participants run into Linux's ephemeral range (ROS 2 docs)
    domain = fresh_domain(1, 100)
    env = ros2_env(domain)
    env['PYTHONPATH'] = str(REPO) + os.pathsep + env.get('PYTHONPATH', '')
    player = subprocess.Popen([sys.executable, '-m', 'vsa_cubebot_control.cli', 'replay', str(bag), '--start-paused',
                               '--transport', transport, '--delay', '0.2', '--quiet'], env=env, cwd=REPO,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while 'paused (space' not in player.stderr.readline():  # services are up once this is printed
            assert time.monotonic() < deadline and player.poll() is None, 'the player did not start'
        # one call after the other, but for the three below: with both transports' players driven at
        # once, more calls side by side made this test slower (11 steps in 7: 17.8 and 25.4 s against
        # 12.3 and 15.5 s on a loaded machine; each ros2 call is mostly CPU for its start-up)
        assert 'paused=True' in _call(domain, 'is_paused', 'IsPaused')
        # play_next and two refused requests (a refusal changes nothing) side by side
        next_, bad_rate, past_end = _calls(domain, ('play_next', 'PlayNext'), ('set_rate', 'SetRate', '{rate: -1.0}'),
                                           ('seek', 'Seek', '{time: {sec: 99, nanosec: 0}}'))
        assert 'success=True' in next_ and 'success=False' in bad_rate and 'success=False' in past_end, \
            (next_, bad_rate, past_end)
        assert 'success=True' in _call(domain, 'seek', 'Seek', '{time: {sec: 10, nanosec: 0}}')   # 1 s before the end
        assert 'success=True' in _call(domain, 'set_rate', 'SetRate', '{rate: 0.01}')  # 0.5 s per message
        assert 'rate=0.01' in _call(domain, 'get_rate', 'GetRate')
        _call(domain, 'toggle_paused', 'TogglePaused')
        assert 'paused=False' in _call(domain, 'is_paused', 'IsPaused')
        _call(domain, 'pause', 'Pause')
        assert 'paused=True' in _call(domain, 'is_paused', 'IsPaused')
        assert 'success=True' in _call(domain, 'set_rate', 'SetRate', '{rate: 100.0}')
        _call(domain, 'resume', 'Resume')   # the rest in 0.01 s: the player ends
        _, err = player.communicate(timeout=60)
    finally:
        if player.poll() is None:
            player.kill()
    assert player.returncode == 0, err
    # message 0 by play_next, then 10.0 .. 10.995 s = messages 1800..1999 after the seek
    assert 'replayed 201 messages' in err, err


@requires_ros2
def test_rosbag2_services_on_both_transports_with_ros2_service_call(tmp_path):
    """A player on the dds transport and one on the ros transport, side by side on their own domains,
    each driven by the same sequence of real ``ros2 service call``s."""
    transports = ['dds', 'ros']     # (requires_ros2 also requires rclpy)
    for name in transports:
        (tmp_path / name).mkdir()
    on_each({name: name for name in transports}, lambda name: _services_drive_a_player(tmp_path / name, name))


def test_replay_timing_with_sim_time_log_times_is_real_pace(tmp_path):
    """A bag recorded on sim time (log times from 0 s) at --rate 1 takes its sim duration."""
    bag = _bag(tmp_path / 'sim.mcap', n=300, t0=0)    # 1.495 s of sim time at 200 Hz
    fake = FakeTransport()
    start = time.monotonic()
    Replayer(fake, BagReader(bag), delay_s=0.0).run()
    assert time.monotonic() - start == pytest.approx(299 * 0.005, abs=0.2)
