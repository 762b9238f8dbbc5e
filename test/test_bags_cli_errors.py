"""``vsa-cubebot record / replay / analyze`` on bad input: exit 2, a clear one-line message, no
traceback, nothing half-written; damaged bags report lost messages and the lost time range."""

import json

import pytest

from vsa_cubebot_control.bags.writer import McapBagWriter, write_bag
from vsa_cubebot_control.transport import messages as m
from proc_util import fresh_domain

pytestmark = pytest.mark.filterwarnings('ignore::DeprecationWarning')


@pytest.fixture(scope='module')
def env():
    return {'ROS_DOMAIN_ID': str(fresh_domain()), 'VSA_CUBEBOT_TRANSPORT': 'dds'}


def _records(n=3000, chunk_every=None):
    """/joint_states at 1 kHz of log time, position[0] = k; log times from 1e9 ns (1 s)."""
    return [('/joint_states', m.JointState(header=m.Header(stamp=m.Time(sec=k // 1000, nanosec=(k % 1000) * 1_000_000)),
                                           name=['j'], position=[float(k)], velocity=[0.0], effort=[0.0]),
             1_000_000_000 + k * 1_000_000) for k in range(n)]


def _inside_the_middle_chunk(path) -> int:
    """A cut position halfway into the chunk that holds the file's midpoint (a cut that falls between
    chunks loses nothing a reader could count; where that is depends on the file's layout)."""
    from mcap.reader import make_reader
    with open(path, 'rb') as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    middle = path.stat().st_size // 2
    chunk = min(chunks, key=lambda c: abs(c.chunk_start_offset + c.chunk_length // 2 - middle))
    return chunk.chunk_start_offset + chunk.chunk_length // 2


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp('bags')
    good = write_bag(d / 'good.mcap', _records(), chunk_size=8 * 1024)
    data = good.read_bytes()
    (d / 'empty.mcap').write_bytes(b'')
    (d / 'head.mcap').write_bytes(data[:40])          # magic + header only: no message readable
    (d / 'cut.mcap').write_bytes(data[:_inside_the_middle_chunk(good)])
    first = bytearray(data)
    start = data.index(b'\x06', 8 + 9)  # an opcode-6 (Chunk) record: the first chunk
    first[start + 200:start + 260] = b'\xa5' * 60     # corrupt inside the first chunk
    (d / 'first_chunk_bad.mcap').write_bytes(bytes(first))
    (d / 'no_meta').mkdir()
    unknown = d / 'unknown.mcap'
    with McapBagWriter(unknown) as w:
        w.add_topic('/custom', 'my_pkg/msg/Thing', 'int32 value\n')
        w.write('/custom', b'\x00\x01\x00\x00\x07\x00\x00\x00', 2000)
    return d


def _clean_error(result, *words):
    assert result.returncode == 2, (result.returncode, result.stderr)
    assert 'Traceback' not in result.stderr, result.stderr
    for w in words:
        assert w in result.stderr, (w, result.stderr)


@pytest.mark.parametrize('command', ['analyze', 'replay'])
def test_unreadable_inputs_exit_2(bags, run_cli, env, command):
    _clean_error(run_cli(command, bags / 'missing.mcap', env=env), 'no such file')
    _clean_error(run_cli(command, bags / 'no_meta', env=env), 'without metadata.yaml')
    _clean_error(run_cli(command, bags / 'empty.mcap', env=env), 'empty or too short')
    (bags / 'bad_meta').mkdir(exist_ok=True)
    (bags / 'bad_meta' / 'metadata.yaml').write_text(': : [ not yaml')
    _clean_error(run_cli(command, bags / 'bad_meta', env=env), 'metadata.yaml')


@pytest.mark.parametrize('args, word', [(['--start', 'nan'], '--start'), (['--end', '-1'], '--end'),
                                        (['--start', 'inf'], '--start'), (['--start', '2', '--end', '1'], '--end')])
@pytest.mark.parametrize('command', ['analyze', 'replay'])
def test_bad_time_window_exit_2(bags, run_cli, env, command, args, word):
    _clean_error(run_cli(command, bags / 'good.mcap', *args, '--quiet' if command == 'replay' else '--json', env=env), word)


def test_replay_with_nothing_to_publish_exit_2(bags, run_cli, env):
    """Nothing readable, only unknown types, or a window past the end: not a 'replayed 0' success."""
    _clean_error(run_cli('replay', bags / 'head.mcap', '--quiet', env=env), 'nothing to replay')
    _clean_error(run_cli('replay', bags / 'unknown.mcap', '--quiet', env=env), 'nothing to replay', '/custom')
    _clean_error(run_cli('replay', bags / 'good.mcap', '--start', '100', '--quiet', env=env), 'nothing to replay', '100')
    _clean_error(run_cli('replay', bags / 'good.mcap', '--delay', '-1', '--quiet', env=env), '--delay')
    _clean_error(run_cli('replay', bags / 'good.mcap', '--topics', '/nope', '--quiet', env=env), '--topics')
    _clean_error(run_cli('replay', bags / 'good.mcap', '--rate', '0', '--quiet', env=env), '--rate')


def test_analyze_with_nothing_analysable_exit_2(bags, run_cli):
    result = run_cli('analyze', bags / 'unknown.mcap')
    assert result.returncode == 2 and 'Traceback' not in result.stderr
    assert 'skipped /custom [my_pkg/msg/Thing]: unknown type' in result.stdout
    assert 'nothing to analyse' in result.stderr


def test_record_bad_arguments_exit_2_and_leave_no_file(tmp_path, run_cli, env):
    for args, word in ((['-o', tmp_path / 'nodir' / 'x.mcap'], 'existing directory'),
                       (['-o', tmp_path / 'x.txt'], '--output'),
                       (['-o', tmp_path / 'x.mcap', '--chunk-size', '0'], 'chunk_size'),
                       (['-o', tmp_path / 'x.mcap', '--chunk-interval', 'nan'], 'chunk_interval'),
                       (['-o', tmp_path / 'x.mcap', '--duration', '-1'], '--duration'),
                       (['-o', tmp_path / 'x.mcap', '--max-messages', '0'], '--max-messages'),
                       (['-o', tmp_path / 'x.mcap', 'bad topic'], 'topic'),
                       (['-o', tmp_path / 'x.mcap', '/a//b'], 'topic name')):
        _clean_error(run_cli('record', *args, '--quiet', env=env), word)
    _clean_error(run_cli('record', '-o', tmp_path / 'x.mcap', env=dict(env, VSA_CUBEBOT_TRANSPORT='bogus')),
                 'VSA_CUBEBOT_TRANSPORT')
    _clean_error(run_cli('record', '-o', tmp_path / 'x.mcap', env=dict(env, ROS_DOMAIN_ID='abc')), 'ROS_DOMAIN_ID')
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_truncated_bag_reports_lost_messages_and_time_range(bags, run_cli):
    result = run_cli('analyze', bags / 'cut.mcap', '--json')
    assert result.returncode == 0, result.stderr
    entry = json.loads(result.stdout)
    read = entry['details']['read']
    assert read['truncated'] and 0 < entry['messages_read'] < 3000
    # what was read is a prefix: the last message read is k = messages_read - 1
    assert read['last_time_s'] == pytest.approx(1.0 + (entry['messages_read'] - 1) * 1e-3)
    assert entry['messages_lost'] > 0 and read['lost_ranges_s']
    (lo, hi), = read['lost_ranges_s'][:1]
    assert lo > read['last_time_s'] - 1e-9 and hi >= lo
    assert read['truncated_after_s'] == pytest.approx(hi)
    text = run_cli('analyze', bags / 'cut.mcap').stdout
    assert 'lost:' in text and 'from the bag start' in text and 'truncated' in text


def test_lost_time_is_relative_to_the_true_bag_start(bags, run_cli):
    """A lost FIRST chunk: the bag starts before the first message read; never a negative or
    epoch-sized 'from the bag start'."""
    result = run_cli('analyze', bags / 'first_chunk_bad.mcap', '--json')
    entry = json.loads(result.stdout)
    read = entry['details']['read']
    assert read['corrupt_chunks'] >= 1 and entry['messages_lost'] > 0
    lo = min(a for a, _ in read['lost_ranges_s'])
    assert lo == pytest.approx(1.0)  # the first message of the bag is at 1 s and was lost
    assert read['first_time_s'] > lo
    text = run_cli('analyze', bags / 'first_chunk_bad.mcap').stdout
    line = [x for x in text.splitlines() if x.strip().startswith('lost:')][0]
    assert line.split()[1] == '0.000', line
    nothing = run_cli('analyze', bags / 'head.mcap')
    assert nothing.returncode == 2
    for x in nothing.stdout.splitlines():
        if x.strip().startswith('lost:'):
            assert float(x.split()[1]) < 10, x


def test_malformed_messages_are_skipped_and_reported(tmp_path, run_cli):
    """Payloads that do not decode (CRC fine, message not): analysed without them, listed."""
    import math
    ros = 'geometry_msgs/msg/PointStamped'
    bag = tmp_path / 'malformed.mcap'
    with McapBagWriter(bag) as w:
        w.add_topic('/vsa_cube_sim/pen_tip', ros, m.schema_text(ros))
        w.add_topic('/circle/desired_path', 'nav_msgs/msg/Path', m.schema_text('nav_msgs/msg/Path'))
        w.write('/circle/desired_path', m.serialize(m.Path(poses=[m.PoseStamped(pose=m.Pose(position=m.Point(
            x=0.05 * math.cos(k / 10), y=0.05 * math.sin(k / 10)))) for k in range(63)])), 1000)
        for k in range(100):  # on the circle: zero error
            a = 2 * math.pi * k / 100
            w.write('/vsa_cube_sim/pen_tip', m.serialize(m.PointStamped(header=m.Header(stamp=m.Time(sec=k)),
                    point=m.Point(x=0.05 * math.cos(a), y=0.05 * math.sin(a)))), 2000 + k)
            if k in (10, 50):
                w.write('/vsa_cube_sim/pen_tip', b'\x00\x01\x00\x00\x01', 2000 + k)
    result = run_cli('analyze', bag, '--json')
    assert result.returncode == 0, result.stderr
    entry = json.loads(result.stdout)
    assert entry['mse_mm2'] < 0.05  # the two garbage messages did not enter the metric
    assert '/vsa_cube_sim/pen_tip: 2 malformed message(s) skipped' in entry['details']['problems']
    only_bad = tmp_path / 'only_bad.mcap'
    with McapBagWriter(only_bad) as w:
        w.add_topic('/vsa_cube_sim/pen_tip', ros, m.schema_text(ros))
        w.add_topic('/circle/desired_path', 'nav_msgs/msg/Path', m.schema_text('nav_msgs/msg/Path'))
        w.write('/circle/desired_path', m.serialize(m.Path(poses=[m.PoseStamped()] * 3)), 1000)
        w.write('/vsa_cube_sim/pen_tip', b'', 2000)
    nothing = run_cli('analyze', only_bad)
    assert nothing.returncode == 2 and 'Traceback' not in nothing.stderr, nothing.stderr


def test_bad_offered_qos_metadata(tmp_path, run_cli, env):
    """Unreadable offered_qos_profiles (a non-integer depth) in a rosbag2 metadata.yaml: a
    BagError from the parser, no traceback from replay; the topic replays with the ROS default."""
    from vsa_cubebot_control.bags.qos import BagQos, parse_offered_qos
    from vsa_cubebot_control.bags.reader import BagReader
    from vsa_cubebot_control.errors import BagError
    with pytest.raises(BagError, match='depth'):
        parse_offered_qos('- depth: abc')
    folder = tmp_path / 'folder'
    folder.mkdir()
    write_bag(folder / 'bag_0.mcap', _records(20), qos={'/joint_states': None})
    (folder / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n'
        '  relative_file_paths: [bag_0.mcap]\n  message_count: 20\n  topics_with_message_count:\n'
        '    - topic_metadata:\n        name: /joint_states\n        type: sensor_msgs/msg/JointState\n'
        '        serialization_format: cdr\n        offered_qos_profiles: "- depth: abc"\n'
        '      message_count: 20\n')
    assert BagReader(folder).topics()['/joint_states'].qos in ([], [BagQos()])
    played = run_cli('replay', folder, '--quiet', '--delay', '0', env=env)
    assert played.returncode == 0 and 'Traceback' not in played.stderr, played.stderr
    assert 'replayed 20 messages' in played.stderr
