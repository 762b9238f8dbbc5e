"""`export --csv` fast path (numpy over whole chunks) against the general path (each message walked),
and the CSV number text against Python's own fixed-point formatting."""

import math

import numpy as np
import pytest

from vsa_cubebot_control.bags import csv_format as cf
from vsa_cubebot_control.bags.export import export_csv
from vsa_cubebot_control.bags.reader import BagReader
from vsa_cubebot_control.bags.writer import write_bag
from vsa_cubebot_control.transport import messages as m


def _python_text(x: float) -> str:
    """The documented rule written with Python's formatting: fixed point with min(12, 15 - digits
    of the integer part) decimals, zeros stripped; repr for NaN, infinities and |x| >= 1e15."""
    if not math.isfinite(x) or abs(x) >= 1e15:
        return repr(float(x))
    text = f'{x:.{min(12, 15 - len(str(int(abs(x)))))}f}'
    text = text.rstrip('0').rstrip('.') if '.' in text else text
    return '0' if text in ('-0', '') else text


def _awkward_floats(rng, n):
    v = 10.0 ** rng.uniform(-15, 15.5, n) * rng.choice([-1.0, 1.0], n)
    v[::5] = [round(x, int(d)) for x, d in zip(v[::5], rng.integers(0, 14, v[::5].size))]  # short decimals
    v[::7] = rng.integers(-10**6, 10**6, v[::7].size) / 8.0            # exact binary halves: ties
    v[:12] = [0.0, -0.0, 0.021000000000000001, 999.9999999999999, 0.0000000000005, -0.0000000000005,
              1e15, 999999999999999.9, np.nan, np.inf, -np.inf, 2.5e-13]
    return v


def test_number_text_is_pythons_fixed_point_text_in_a_column_and_alone():
    rng = np.random.default_rng(7)
    v = _awkward_floats(rng, 60_000)
    column = cf.cell_texts(cf.number_cell(v))
    assert column == [_python_text(x) for x in v]
    assert [cf.format_number(x) for x in v[:2000]] == column[:2000]
    f32 = rng.normal(0, 30, 500).astype(np.float32)      # float32 fields print their float64 value
    assert cf.cell_texts(cf.number_cell(f32)) == [_python_text(float(x)) for x in f32]
    ints = np.array([0, -1, 7, -2**63, 2**63 - 1], dtype=np.int64)
    assert cf.cell_texts(cf.number_cell(ints)) == [str(int(x)) for x in ints]
    assert cf.cell_texts(cf.number_cell(np.array([2**64 - 1, 3], dtype=np.uint64))) == [str(2**64 - 1), '3']
    assert cf.cell_texts(cf.number_cell(np.array([True, False]))) == ['1', '0']
    assert cf.cell_texts(cf.time_cell(np.array([-1_500_000_000, 0, 1_000_000_001, 5 * 10**17]))) == [
        '-1.5', '0', '1.000000001', '500000000']


def _random_bag(path, rng, n=3000):
    """Topics of several types with random values (NaN, inf, huge, tiny, ties); JointState and
    WrenchStamped keep one layout (fast path), Float64MultiArray changes length now and then."""
    records = []
    names = ['shoulder', 'elbow, "outer"', 'wrist']       # a comma and quotes: quoted CSV text
    for k in range(n):
        t = 1_000_000_000 + k * 1_000_000
        stamp = m.Time(sec=int(rng.integers(-5, 10**6)), nanosec=int(rng.integers(0, 10**9)))
        f = _awkward_floats(rng, 12)
        records.append(('/joint_states', m.JointState(header=m.Header(stamp=stamp, frame_id='base_link'), name=names,
                                                      position=list(f[:3]), velocity=list(f[3:6]), effort=[]), t))
        records.append(('/wrench', m.WrenchStamped(header=m.Header(stamp=stamp, frame_id='tip'),
                                                   wrench=m.Wrench(force=m.Vector3(x=f[6], y=f[7], z=f[8]),
                                                                   torque=m.Vector3(x=f[9], y=f[10], z=f[11]))), t + 1))
        records.append(('/flag', m.Bool(data=bool(k % 3)), t + 2))
        size = 2 if k % 500 else 3
        records.append(('/array', m.Float64MultiArray(data=list(rng.normal(0, 1e3, size))), t + 3))
    return write_bag(path, records, chunk_size=64 * 1024)


def _exported(result):
    return {t.topic: (open(t.file, 'rb').read(), t.fast, t.messages) for t in result.topics}


def test_fast_and_general_paths_write_the_same_bytes_on_random_messages(tmp_path):
    bag = _random_bag(tmp_path / 'r.mcap', np.random.default_rng(3))
    fast = _exported(export_csv(bag, tmp_path / 'fast'))
    general = _exported(export_csv(bag, tmp_path / 'general', fast=False))
    assert set(fast) == {'/joint_states', '/wrench', '/flag', '/array'}
    for topic, (data, used_fast, count) in fast.items():
        assert count == 3000 and general[topic][2] == 3000
        assert not general[topic][1]
        assert data == general[topic][0], topic
    assert fast['/joint_states'][1] and fast['/wrench'][1] and fast['/flag'][1]
    assert not fast['/array'][1]                     # the array's length changes: walked message by message
    assert b'"elbow, ""outer"""' in fast['/joint_states'][0].split(b'\n')[1]
    # a window: the same rows either way
    a = _exported(export_csv(bag, tmp_path / 'wf', start_s=0.5, end_s=1.5))
    b = _exported(export_csv(bag, tmp_path / 'wg', start_s=0.5, end_s=1.5, fast=False))
    assert {t: v[0] for t, v in a.items()} == {t: v[0] for t, v in b.items()}
    assert a['/joint_states'][2] == 1001


def test_collect_rows_reads_what_the_record_walk_reads(tmp_path):
    """Uniform one-topic chunks (sliced with numpy) and mixed chunks (walked), intact and truncated."""
    rng = np.random.default_rng(5)
    records = [('/js', m.JointState(name=['a', 'b'], position=list(rng.normal(size=2))), 10**9 + k * 10**6)
               for k in range(4000)]
    records += [('/mixed_a', m.Float64(data=float(k)), 5 * 10**9 + k * 10**6) for k in range(500)]
    records += [('/mixed_b', m.Bool(data=bool(k % 2)), 5 * 10**9 + k * 10**6 + 1) for k in range(500)]
    records.sort(key=lambda r: r[2])
    bag = write_bag(tmp_path / 'u.mcap', records, chunk_size=8 * 1024)
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(bag.read_bytes()[:int(bag.stat().st_size * 0.7)])   # no summary: sequential mode
    for path in (bag, cut):
        walk, arrays = BagReader(path), BagReader(path)
        expect = walk.collect(['/js', '/mixed_a', '/mixed_b'])
        got = arrays.collect_rows(['/js', '/mixed_a', '/mixed_b'])
        for topic, (times, datas) in expect.items():
            g_times, g_data = got[topic]
            assert g_times.tolist() == times
            rows = [bytes(r) for r in g_data] if isinstance(g_data, np.ndarray) else [bytes(d) for d in g_data]
            assert rows == [bytes(d) for d in datas]
        assert isinstance(got['/js'][1], np.ndarray) and got['/js'][1].shape[0] == len(expect['/js'][0])
        for field in ('messages_read', 'messages_lost', 'skipped_messages', 'first_time_ns', 'last_time_ns',
                      'corrupt_chunks', 'truncated', 'lost_estimated', 'lost_ranges', 'problems', 'summary_used',
                      'truncated_after_ns'):
            assert getattr(arrays.report, field) == getattr(walk.report, field), (path.name, field)


@pytest.mark.parametrize('chunk', [1024, 1 << 20])
def test_fast_export_of_a_uniform_stream_has_one_row_per_message(tmp_path, chunk):
    n = 5000
    records = [('/js', m.JointState(header=m.Header(stamp=m.Time(sec=k // 1000, nanosec=(k % 1000) * 10**6)),
                                    name=['a'], position=[k * 0.001]), 10**9 + k * 10**6) for k in range(n)]
    bag = write_bag(tmp_path / 's.mcap', records, chunk_size=chunk)
    (entry,) = export_csv(bag, tmp_path / 'csv').topics
    assert entry.fast and entry.messages == n
    lines = open(entry.file).read().splitlines()
    assert len(lines) == n + 1
    assert lines[1].split(',') == ['1', '0', '', 'a', '0']
    assert lines[1235].split(',') == ['2.234', '1.234', '', 'a', '1.234']
