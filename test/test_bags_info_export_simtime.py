"""`info` (summary only, fallback scan), `export --csv`, sim-time recording, `bag repair` of a
SIGKILLed recorder, and the bag items of issue 14 (overwrite, --plots on a file, malformed topics)."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vsa_cubebot_control.bags.export import export_csv
from vsa_cubebot_control.bags.info import bag_info
from vsa_cubebot_control.bags.reader import BagReader
from vsa_cubebot_control.bags.recorder import Recorder
from vsa_cubebot_control.bags.writer import McapBagWriter, write_bag
from vsa_cubebot_control.transport import QoS, create_transport
from vsa_cubebot_control.transport import messages as m

from bag_recording import sigkilled_recording
from proc_util import REPO, fresh_domain, make_env

pytestmark = pytest.mark.filterwarnings('ignore::DeprecationWarning')
PEER = str(Path(__file__).resolve().parent / 'bags_peer.py')
JS = 'sensor_msgs/msg/JointState'
WALL0 = 1_700_000_000_000_000_000


def _js(k, stamp_ns):
    return m.JointState(header=m.Header(stamp=m.Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), frame_id='base'),
                        name=['a', 'b', 'c'], position=[0.5 * k, -0.25 * k, 1e-3 * k], velocity=[1.0, 2.0, 3.0],
                        effort=[])


@pytest.fixture(scope='module')
def wall_bag(tmp_path_factory):
    """An 'old' bag: log times on the system clock, sim time only in the stamps and /clock."""
    d = tmp_path_factory.mktemp('wall')
    records = []
    for k in range(2000):
        sim = 10**9 + k * 5_000_000                       # 200 Hz of sim time
        log = WALL0 + k * 2_500_000                       # received twice as fast (lockstep sim)
        records.append(('/clock', m.Clock(clock=m.Time(sec=sim // 10**9, nanosec=sim % 10**9)), log))
        records.append(('/joint_states', _js(k, sim), log + 1000))
    return write_bag(d / 'wall.mcap', records, chunk_size=16 * 1024)


# -- info -----------------------------------------------------------------------------------
def test_info_reads_the_summary_only(wall_bag, tmp_path):
    info = bag_info(wall_bag)
    assert info.summary_only and not info.warnings
    assert info.messages == 4000 and info.chunks > 3 and info.compression == ['zstd']
    assert (info.start_ns, info.end_ns) == (WALL0, WALL0 + 1999 * 2_500_000 + 1000)
    counts = {t.topic: (t.type, t.count, t.serialization_format) for t in info.topics}
    assert counts == {'/clock': ('rosgraph_msgs/msg/Clock', 2000, 'cdr'),
                      '/joint_states': (JS, 2000, 'cdr')}
    assert info.clock == 'system'
    # summary only: with every chunk's bytes destroyed (summary intact) the counts still come out
    data = bytearray(wall_bag.read_bytes())
    summary_at = int.from_bytes(data[-28:-20], 'little')  # footer record: summary start offset
    for k in range(200, summary_at - 100, 97):
        data[k] ^= 0xFF
    broken = tmp_path / 'chunks_broken.mcap'
    broken.write_bytes(bytes(data))
    assert bag_info(broken).messages == 4000 and bag_info(broken).summary_only
    reader = BagReader(broken)
    list(reader.messages())
    assert reader.report.messages_lost > 0          # a real read sees the damage


def test_info_falls_back_to_a_scan_with_a_warning(wall_bag, tmp_path, run_cli):
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(wall_bag.read_bytes()[:len(wall_bag.read_bytes()) * 2 // 3])
    info = bag_info(cut)
    assert not info.summary_only and info.warnings and 'no intact summary' in info.warnings[0]
    assert 0 < info.messages < 4000
    assert {t.topic: t.count for t in info.topics}['/joint_states'] == sum(
        1 for msg in BagReader(cut).messages() if msg.topic == '/joint_states')
    res = run_cli('info', cut, '--json')
    assert res.returncode == 0 and 'warning' in res.stderr and 'no intact summary' in res.stderr
    out = json.loads(res.stdout)
    assert out['summary_only'] is False and out['messages'] == info.messages
    assert out['topics'][1]['offered_qos'][0]['reliability'] == 'reliable'
    text = run_cli('info', wall_bag)
    assert text.returncode == 0 and 'Topic: /joint_states | Type: sensor_msgs/msg/JointState | Count: 2000' in text.stdout
    assert 'system time' in text.stdout


# -- export ---------------------------------------------------------------------------------
def test_export_csv_columns_units_and_values(wall_bag, tmp_path, run_cli):
    res = run_cli('export', wall_bag, '--csv', tmp_path / 'csv', '--topics', '/joint.*')
    assert res.returncode == 0, res.stderr
    rows = list(csv.reader((tmp_path / 'csv' / 'joint_states.csv').open()))
    header, body = rows[0], rows[1:]
    assert header[:3] == ['time [s]', '/joint_states/header/stamp [s]', '/joint_states/header/frame_id']
    assert '/joint_states/position[2] [rad]' in header and '/joint_states/velocity[1] [rad/s]' in header
    assert '/joint_states/name[0]' in header and not any('effort' in h for h in header)  # empty sequence
    assert len(body) == 2000 and not (tmp_path / 'csv' / 'clock.csv').exists()
    col = {h: k for k, h in enumerate(header)}
    # values decoded independently (rosbags) against the CSV text
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    with AnyReader([wall_bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic == '/joint_states']
        decoded = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]
    for row, msg in zip(body, decoded):
        assert float(row[col['/joint_states/position[0] [rad]']]) == msg.position[0]
        assert float(row[col['/joint_states/position[2] [rad]']]) == pytest.approx(msg.position[2], rel=1e-12, abs=1e-15)
        assert float(row[col['/joint_states/header/stamp [s]']]) == pytest.approx(
            msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, abs=1e-9)
        assert row[col['/joint_states/name[1]']] == 'b' and row[col['/joint_states/header/frame_id']] == 'base'
    # first column: sim time from the recorded /clock (a wall-clock bag): equals the stamps here
    t = np.array([float(r[0]) for r in body])
    stamps = np.array([float(r[1]) for r in body])
    assert np.max(np.abs(t - stamps)) < 3e-6   # the 1 us log offset of each state, mapped at 2 sim s per log s
    assert 'sim time from the recorded /clock' in res.stderr


def test_export_window_and_damaged_bag(wall_bag, tmp_path):
    result = export_csv(wall_bag, tmp_path / 'w', topics=['/joint_states'], start_s=1.0, end_s=2.0)
    (entry,) = result.topics
    # joint states logged at k x 2.5 ms + 1 us after the first message; 1.0..2.0 s -> k = 400..799
    assert entry.messages == 400
    from vsa_cubebot_control.bags.reader import _McapFile
    pf = _McapFile(wall_bag)
    assert pf.read_summary()
    start = pf.chunk_indexes[1].chunk_start_offset   # the second chunk
    pf.close()
    data = bytearray(wall_bag.read_bytes())
    data[start + 200:start + 260] = b'\xa5' * 60
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(bytes(data))
    result = export_csv(bad, tmp_path / 'bad')
    assert result.report.messages_lost > 0 and result.report.lost_ranges
    exported = sum(t.messages for t in result.topics)
    assert exported == 4000 - result.report.messages_lost
    lines = (tmp_path / 'bad' / 'joint_states.csv').read_text().splitlines()
    assert len(lines) - 1 == next(t.messages for t in result.topics if t.topic == '/joint_states')


def test_export_varying_layouts_take_the_slow_path(tmp_path):
    bag = write_bag(tmp_path / 'v.mcap', [('/joint_states', m.JointState(name=['a'] * (k % 3 + 1),
                                                                         position=[float(k)] * (k % 3 + 1)), k)
                                          for k in range(30)])
    result = export_csv(bag, tmp_path / 'v')
    (entry,) = result.topics
    assert not entry.fast and entry.messages == 30
    rows = list(csv.reader((tmp_path / 'v' / 'joint_states.csv').open()))
    assert rows[0][-1] == '/joint_states/position[2]' and rows[3][-1] == '2' and rows[1][-1] == ''


# -- sim time -------------------------------------------------------------------------------
def test_recorder_use_sim_time_parameter_logs_clock_time(tmp_path):
    """A recorder whose transport has use_sim_time:=true takes log times from /clock."""
    os.environ['ROS_DOMAIN_ID'] = str(fresh_domain())
    rec_t = create_transport('sim_recorder', backend='dds', parameter_overrides=['use_sim_time:=true'])
    pub_t = create_transport('sim_pub', backend='dds')
    clock = pub_t.create_publisher(m.Clock, '/clock', QoS.CLOCK)
    js = pub_t.create_publisher(m.JointState, '/joint_states', QoS.STREAM)
    writer = McapBagWriter(tmp_path / 's.mcap')
    recorder = Recorder(rec_t, writer, ['/joint_states'], discovery_period_s=0.05)
    try:
        assert recorder.use_sim_time
        assert rec_t.spin_until(lambda: js.get_subscription_count() > 0 and clock.get_subscription_count() > 0, 20)
        for k in range(1, 6):
            clock.publish(m.Clock(clock=m.Time(sec=100 + k, nanosec=0)))
            assert rec_t.spin_until(lambda: recorder.sim_now_ns == (100 + k) * 10**9, 10)
            js.publish(_js(k, (100 + k) * 10**9))
            assert rec_t.spin_until(lambda: recorder.counts.get('/joint_states', 0) == k, 10)
    finally:
        recorder.close()
        writer.close()
        rec_t.shutdown()
        pub_t.shutdown()
    logs = [msg.log_time_ns for msg in BagReader(tmp_path / 's.mcap').messages()]
    assert logs == [(100 + k) * 10**9 for k in range(1, 6)]


def test_record_use_sim_time_gives_one_rate_per_topic(tmp_path, run_cli):
    """`record --use-sim-time` of a lockstep sim running 4x faster than real time: log times
    are sim time, so analyze shows 200 Hz from the log times and the stamps alike."""
    env = make_env(fresh_domain())
    env['VSA_CUBEBOT_TRANSPORT'] = 'dds'
    out = tmp_path / 'sim.mcap'
    rec = subprocess.Popen([sys.executable, '-m', 'vsa_cubebot_control.cli', 'record', '-o', str(out), '/clock',
                            '/joint_states', '--use-sim-time', '--quiet'], env=env, cwd=REPO,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sim = subprocess.Popen([sys.executable, PEER, 'simclock', '400', '5', '4', '--wait-subs', '1'], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert 'PUBLISHED 400' in sim.communicate(timeout=120)[0]
        time.sleep(1.0)
    finally:
        rec.send_signal(signal.SIGINT)
        _, err = rec.communicate(timeout=60)
    assert rec.returncode == 0, err
    reader = BagReader(out)
    js = [(msg.log_time_ns, reader.decode(msg)) for msg in reader.messages(topics=['/joint_states'])]
    assert len(js) == 400
    logs = np.array([t for t, _ in js])
    stamps = np.array([msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec for _, msg in js])
    # each logged at the sim time it was received at: mostly its own step; a state that waited in
    # the recorder's queue (a loaded machine) gets a later clock, as with ros2 bag record
    # --use-sim-time; never the wall clock (which ran 4x slower, and from 1.7e18 ns)
    assert logs.min() >= 5_000_000_000 and logs.max() <= 7_000_000_000 + 250_000_000, logs
    assert abs(np.median(logs - stamps)) <= 5_000_000
    assert (logs.max() - logs.min()) * 1e-9 == pytest.approx(399 * 0.005, abs=0.06)
    assert bag_info(out).clock == 'sim'
    res = run_cli('analyze', out)
    assert 'log times (and topic rates): sim time' in res.stdout
    line = next(x for x in res.stdout.splitlines() if x.strip().startswith('/joint_states ['))
    assert float(line.split(',')[-1].split('Hz')[0]) == pytest.approx(200.0, rel=0.04)


def test_old_wall_clock_bags_still_read_and_say_so(wall_bag, run_cli):
    res = run_cli('analyze', wall_bag)
    assert res.returncode == 0, res.stderr
    assert 'log times (and topic rates): system time' in res.stdout
    line = next(x for x in res.stdout.splitlines() if x.startswith('joint states:'))
    assert 's of header stamps' in line and 'Hz' not in line   # the stamps' span, not a second rate


# -- issue 14 items ---------------------------------------------------------------------------
def test_record_refuses_to_replace_an_existing_bag(tmp_path, run_cli):
    for name in ('old.mcap', 'crashed.mcap.part'):
        existing = tmp_path / name
        existing.write_bytes(b'precious')
        target = tmp_path / name.replace('.part', '')
        res = run_cli('record', '-o', target, '--duration', '1', env={'VSA_CUBEBOT_TRANSPORT': 'dds'})
        assert res.returncode == 2 and 'Traceback' not in res.stderr, res.stderr
        assert len(res.stderr.strip().splitlines()) == 1 and '--overwrite' in res.stderr
        assert existing.read_bytes() == b'precious'


def test_record_overwrite_replaces(tmp_path, run_cli):
    target = tmp_path / 'again.mcap'
    target.write_bytes(b'old')
    env = {'VSA_CUBEBOT_TRANSPORT': 'dds', 'ROS_DOMAIN_ID': str(fresh_domain())}
    res = run_cli('record', '-o', target, '--duration', '0.5', '--overwrite', '--quiet', env=env)
    assert res.returncode == 0, res.stderr
    assert target.read_bytes()[:8] == b'\x89MCAP0\r\n'


def test_analyze_plots_pointing_at_a_file_is_a_one_line_error(wall_bag, tmp_path, run_cli):
    target = tmp_path / 'not_a_dir.png'
    target.write_bytes(b'x')
    res = run_cli('analyze', wall_bag, '--plots', target)
    assert res.returncode == 2 and 'Traceback' not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and '--plots' in res.stderr and 'not a file' in res.stderr


def test_analyze_says_malformed_not_missing(tmp_path, run_cli):
    path = tmp_path / 'malformed.mcap'
    with McapBagWriter(path) as w:
        w.add_topic('/joint_states', JS, m.schema_text(JS), type_hash=m.type_hash(JS))
        for k in range(20):
            w.write('/joint_states', b'\x00\x01\x00\x00' + b'\xff' * 9, 10**9 + k * 10**6)
    res = run_cli('analyze', path)
    assert 'every message on /joint_states (20) is malformed' in res.stdout
    assert 'missing /joint_states' not in res.stdout


def test_bag_repair_of_a_sigkilled_recorder_opens_in_rosbags(tmp_path, run_cli):
    """issue 14 item 9: `vsa-cubebot bag repair` (and `reindex`) of a real SIGKILLed recorder."""
    from rosbags.highlevel import AnyReader
    env = make_env(fresh_domain())
    env['VSA_CUBEBOT_TRANSPORT'] = 'dds'
    out = tmp_path / 'killed.mcap'
    part = sigkilled_recording(env, out, 16384, timeout=90, cwd=REPO)
    with pytest.raises(Exception):                 # what users hit today: rosbags cannot open it
        with AnyReader([part]) as ar:
            list(ar.messages())
    res = run_cli('bag', 'repair', part)
    assert res.returncode == 0, res.stderr
    assert out.is_file() and 'wrote' in res.stderr
    expected = [msg.data for msg in BagReader(part).messages()]
    with AnyReader([out]) as ar:
        got = [raw for _, _, raw in ar.messages()]
    assert got == expected and len(got) > 100
    again = run_cli('bag', 'reindex', part)           # the target exists now: refused
    assert again.returncode == 2 and '--overwrite' in again.stderr
    assert run_cli('bag', 'reindex', part, '-o', tmp_path / 'r.mcap').returncode == 0
