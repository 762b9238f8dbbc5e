"""bench_servo_loop's bookkeeping of the closed-loop runs: the pooled echo floor, the interval
verdicts and the saved runs (--save-runs / --from-runs), on made-up runs with hand-counted figures."""

import os
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parent.parent / 'bench'
sys.path.insert(0, str(BENCH))
import bench_servo_loop as loop  # noqa: E402


def run(missed: int, checked: int, latency_ms=(0.2, 0.3, 0.4), cpu_us: float = 100.0) -> dict:
    """One run as run_loop returns it (the fields the tables read)."""
    stamps = np.arange(missed, dtype=np.int64) * 10_000_000        # misses 10 ms apart: one stall each
    return {'latency_ns': (np.asarray(latency_ms) * 1e6).astype(np.int64), 'missed': missed,
            'missed_stamps_ns': stamps, 'checked': checked, 'overruns': 0, 'stale_steps': 0, 'stale_checked': checked,
            'late_ticks': 0, 'ticks': checked, 'first_counted_ns': 1, 'cpu_us': cpu_us, 'sim_cpu_us': 200.0,
            'wakeups': 2.0, 'sim_wakeups': 3.0}


def test_the_floor_pools_both_echo_columns_round_by_round():
    floor = [[run(3, 1000), run(5, 1000)], [run(0, 2000), run(2, 2000)]]
    # (3 + 5 + 0 + 2) misses in (1000 + 1000 + 2000 + 2000) cycles
    assert loop.missed_fraction(floor) == pytest.approx(10 / 6000)
    assert len(loop.flat_runs(floor)) == 4
    servo = [run(4, 1000), run(2, 2000)]
    assert loop.round_ratios(servo, floor, loop.missed_fraction) == pytest.approx([(4 / 1000) / (8 / 2000),
                                                                                 (2 / 2000) / (2 / 4000)])
    assert loop.pooled(loop.flat_runs(floor))['stalls'] == 10


def test_the_interval_verdicts():
    assert loop.interval_decision(0.5, 1.4, 1.5).startswith('met')
    assert loop.interval_decision(1.6, 3.0, 1.5).startswith('missed')
    assert loop.interval_decision(0.9, 2.0, 1.5).startswith('undecided at this length')
    assert loop.interval_decision(float('nan'), float('nan'), 1.5).startswith('undecided: no misses')


def test_a_column_against_itself_gives_an_interval_around_one():
    rng = np.random.default_rng(3)
    rounds = [run(int(m), 30_000) for m in rng.poisson(30, 40)]
    lo, hi = loop.bootstrap_interval(rounds, rounds, loop.missed_fraction)
    assert lo == pytest.approx(1.0) and hi == pytest.approx(1.0)
    other = [run(int(m), 30_000) for m in rng.poisson(90, 40)]      # three times the misses
    lo, hi = loop.bootstrap_interval(other, rounds, loop.missed_fraction)
    assert 2.5 < lo < 3.0 < hi < 3.5


def columns(seed_missed: int) -> dict:
    return {('rt', p, 'dds'): [run(seed_missed + k + i, 1000 + 10 * k) for k in range(2)]
            for i, p in enumerate(('echo', 'servo', 'echo2'))}


def test_saved_runs_read_back_and_pool_the_rounds_of_several_files(tmp_path):
    first, second = columns(0), columns(7)
    loop.save_runs(tmp_path / 'a.npz', first, {'seconds': 30.0, 'algorithm': 'jacobian_transpose', 'load': 'quiet'})
    loop.save_runs(tmp_path / 'b.npz', second, {'seconds': 30.0, 'algorithm': 'jacobian_transpose', 'load': 'churn'})
    assert not list(tmp_path.glob('.*.tmp'))                           # written through a temp file + rename
    runs, meta = loop.load_runs([tmp_path / 'a.npz', tmp_path / 'b.npz'])
    assert meta['seconds'] == 30.0 and meta['modes'] == ['rt'] and meta['partners'] == ['echo', 'servo', 'echo2']
    assert 'quiet' in meta['load'] and 'churn' in meta['load']
    servo = runs[('rt', 'servo', 'dds')]
    assert [int(r['missed']) for r in servo] == [1, 2, 8, 9]             # file a's rounds, then file b's
    assert [int(r['checked']) for r in servo] == [1000, 1010, 1000, 1010]
    np.testing.assert_array_equal(servo[2]['latency_ns'], first[('rt', 'servo', 'dds')][0]['latency_ns'])
    assert float(servo[0]['cpu_us']) == 100.0


def test_bad_saved_runs_are_refused_by_name(tmp_path):
    junk = tmp_path / 'junk.npz'
    junk.write_bytes(b'not a zip file at all')
    with pytest.raises(SystemExit, match='junk.npz: not a file of --save-runs .*no zip header'):
        loop.load_runs([junk])
    with pytest.raises(SystemExit, match='missing.npz: not a file of --save-runs'):
        loop.load_runs([tmp_path / 'missing.npz'])
    np.savez(tmp_path / 'other.npz', x=np.zeros(3))                   # an .npz, but not of --save-runs
    with pytest.raises(SystemExit, match='other.npz: not a file of --save-runs'):
        loop.load_runs([tmp_path / 'other.npz'])
    uneven = columns(0)
    uneven[('rt', 'servo', 'dds')].pop()
    loop.save_runs(tmp_path / 'uneven.npz', uneven, {'seconds': 1.0, 'algorithm': 'x', 'load': ''})
    with pytest.raises(SystemExit, match='uneven.npz: the columns have different numbers of rounds'):
        loop.load_runs([tmp_path / 'uneven.npz'])
    loop.save_runs(tmp_path / 'a.npz', columns(0), {'seconds': 1.0, 'algorithm': 'x', 'load': ''})
    fewer = {k: v for k, v in columns(0).items() if k[1] != 'echo2'}
    loop.save_runs(tmp_path / 'b.npz', fewer, {'seconds': 1.0, 'algorithm': 'x', 'load': ''})
    runs, meta = loop.load_runs([tmp_path / 'a.npz', tmp_path / 'b.npz'])   # only the columns both have
    assert sorted(runs) == [('rt', 'echo', 'dds'), ('rt', 'servo', 'dds')]
    assert meta['left_out'] == [('rt', 'echo2', 'dds')] and meta['partners'] == ['echo', 'servo']
    assert len(runs[('rt', 'servo', 'dds')]) == 2 * len(columns(0)[('rt', 'servo', 'dds')])
    elsewhere = {('normal', p, t): v for (_m, p, t), v in columns(0).items()}
    loop.save_runs(tmp_path / 'c.npz', elsewhere, {'seconds': 1.0, 'algorithm': 'x', 'load': ''})
    with pytest.raises(SystemExit, match='c.npz: no column in common'):
        loop.load_runs([tmp_path / 'a.npz', tmp_path / 'c.npz'])


def test_steal_time_reads_proc_stat_and_only_grows():
    """The table's host steal row: /proc/stat's steal field (the 8th number of the cpu line, USER_HZ
    ticks) in ns, never decreasing."""
    first = loop.steal_ns()
    fields = Path('/proc/stat').read_text().split('\n', 1)[0].split()
    assert fields[0] == 'cpu' and len(fields) >= 9
    read_between = int(fields[8]) * 1_000_000_000 // os.sysconf('SC_CLK_TCK')
    assert 0 <= first <= read_between <= loop.steal_ns()


def test_rounds_with_host_steal_are_left_out_whole():
    def stolen(missed, steal):
        r = run(missed, 1000)
        r['steal_us'] = steal
        return r
    echo = [stolen(1, 0.5), stolen(9, 12.0), stolen(1, 1.0), stolen(2, 0.2)]
    servo = [stolen(2, 0.4), stolen(1, 0.3), stolen(30, 3.5), stolen(1, 3.0)]
    echo2 = [stolen(1, 0.1), stolen(1, 0.2), stolen(1, 0.9), stolen(2, np.nan)]
    kept, left_out = loop.undisturbed_rounds([echo, servo, echo2], 3.0)
    # round 2: echo 12 us; round 3: servo 3.5 us; round 4: echo2 has no figure (unreadable counts as disturbed)
    assert kept == [0]
    assert [k for k, _ in left_out] == [1, 2, 3]
    assert left_out[0][1] == 12.0 and left_out[1][1] == 3.5 and left_out[2][1] == float('inf')
    kept, _ = loop.undisturbed_rounds([echo, servo], 3.0)   # 3.0 itself is kept
    assert kept == [0, 3]
    floor = [[e, e2] for e, e2 in zip(echo, echo2)]
    lines = loop.undisturbed_lines(servo, floor, [echo, servo], 3.0, 'floor')
    assert '2 of 4; left out: 2 (12.0 us), 3 (3.5 us)' in lines[0]
    # rounds 1 and 4: servo (2 + 1) / 2000 against the floor (1 + 1 + 2 + 2) / 4000
    assert 'servo/floor missed 1.00,' in lines[1]
    assert loop.undisturbed_rounds([[run(1, 10)], [run(2, 10)]], 3.0) is None    # runs saved without steal
