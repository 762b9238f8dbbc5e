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


MS = 1_000_000           # ns
T0 = 1_700_000_000 * 1_000_000_000       # a wall-clock origin (ns)


def shared_record() -> dict:
    """A made-up latency file of bench/shared_loop_sim.py: two partners, segments of 100 ms (0, 1, 0, 1),
    a state every ms, each answered 0.3 ms later by the partner it went to, except the ones placed below."""
    states = T0 + np.arange(400) * MS
    answers = {int(s): int(s) + 3 * MS // 10 for s in states}
    answers[T0 + 50 * MS] = T0 + 50 * MS + 15 * MS // 10       # partner 0: answered 1.5 ms late -> missed
    answers[T0 + 99 * MS] = T0 + 99 * MS + 12 * MS // 10       # partner 0's last state before the switch: missed
    del answers[T0 + 150 * MS]                                  # partner 1: never answered; 151's answer is too late
    answers[T0 + 170 * MS] = T0 + 170 * MS + 9 * MS // 10      # partner 1: 0.9 ms, in time
    del answers[T0 + 250 * MS]                                  # partner 0: never answered -> missed
    answers[T0 + 300 * MS] = T0 + 300 * MS + 5 * MS            # partner 1: 5 ms, but in the skipped first 2 ms
    source = np.array(sorted(answers), dtype=np.int64)
    arrival = np.array([answers[s] for s in source], dtype=np.int64)
    return {'published_ns': states, 'latency_ns': arrival - source, 'latency_source_ns': source,
            'segment_start_ns': T0 + np.array([0, 100, 200, 300]) * MS, 'segment_partner': np.array([0, 1, 0, 1]),
            'partners': np.array(['echo', 'servo']), 'deadline_ns': MS, 'capacity': 200_000, 'overruns': 0,
            'stale_steps': 0, 'stale_checked': 400, 'late_ticks': 0, 'ticks': 400, 'idle_commands': np.array([0, 7])}


def test_a_shared_run_is_split_among_its_partners_by_segment():
    split = loop.split_shared_run(shared_record(), (T0, T0 + 390 * MS), 2 * MS)
    echo, servo = split['echo'], split['servo']
    # served: echo 0-99 and 200-299 ms; servo 100-199 and 300-389 (the window ends 1 ms after 389)
    assert echo['served'] == 200 and servo['served'] == 190
    # counted: less the first 2 ms of each segment
    assert echo['checked'] == 196 and servo['checked'] == 186
    assert echo['missed'] == 3 and sorted(echo['missed_stamps_ns'] - T0) == [50 * MS, 99 * MS, 250 * MS]
    assert servo['missed'] == 1 and list(servo['missed_stamps_ns'] - T0) == [150 * MS]
    # latency samples go with the partner whose counted state they answer
    assert echo['latency_ns'].size == 195 and servo['latency_ns'].size == 185
    assert sorted(echo['latency_ns'])[-2:] == [12 * MS // 10, 15 * MS // 10]
    assert max(servo['latency_ns']) == 9 * MS // 10
    assert echo['idle_commands'] == 0 and servo['idle_commands'] == 7
    # without the skip the 5 ms answer of state 300 counts
    assert loop.split_shared_run(shared_record(), (T0, T0 + 390 * MS), 0)['servo']['missed'] == 2
    # a partner that answered nothing missed every state it was served
    record = shared_record()
    segment = (record['latency_source_ns'] - T0) // (100 * MS)
    keep = segment % 2 == 0
    record['latency_ns'], record['latency_source_ns'] = record['latency_ns'][keep], record['latency_source_ns'][keep]
    silent = loop.split_shared_run(record, (T0, T0 + 390 * MS), 2 * MS)
    assert silent['servo']['missed'] == silent['servo']['checked'] == 186 and silent['servo']['latency_ns'].size == 0
    assert silent['echo']['missed'] == 3


def test_a_shared_run_that_filled_the_sims_buffers_is_refused():
    record = shared_record()
    record['capacity'] = 400
    with pytest.raises(SystemExit, match='first 400 stamps'):
        loop.split_shared_run(record, (T0, T0 + 390 * MS), 0)
    del record['segment_partner']
    with pytest.raises(SystemExit, match="no 'segment_partner'"):
        loop.split_shared_run(record, (T0, T0 + 390 * MS), 0)


def test_the_shared_sim_serves_each_partner_as_often_after_each_neighbour():
    import shared_loop_sim
    for count in (2, 3, 4):
        order = [shared_loop_sim.partner_of_segment(s, count) for s in range(12 * count)]
        assert all(order.count(k) == 12 for k in range(count))
        pairs = list(zip(order, order[1:] + order[:1]))       # (the schedule repeats after 2 rounds)
        assert all(a != b for a, b in pairs)                  # a switch at every segment
        for k in range(count):
            after = [a for a, b in pairs if b == k]
            assert after.count((k - 1) % count) == after.count((k + 1) % count) > 0
    assert [shared_loop_sim.partner_of_segment(s, 3) for s in range(6)] == [0, 1, 2, 0, 2, 1]


@pytest.mark.integration
@pytest.mark.slow
def test_a_shared_loop_serves_the_echo_and_the_servo_in_turn_on_dds():
    """Real processes on one DDS domain: bench/shared_loop_sim.py serving the echo and the servo in
    turn (0.25 s each). Each gets its share of the states and answers them; what a partner sends
    while it is not served is dropped: the servo here keeps its default 50 ms stale_timeout, so its
    watchdog commands the fallback while it waits (what the bench's own SHARED_STALE_TIMEOUT_S avoids)."""
    import argparse
    args = argparse.Namespace(seconds=1.5, segment_s=0.25, segment_skip_ms=0.0, dds_config=None,
                              algorithm='jacobian_transpose', servo_param=['stale_timeout:=0.05'],
                              echo_busy_us=(0.0, 0.0))
    try:
        split = loop.run_shared_loop(['echo', 'servo'], 'normal', 'dds', args, '[test]')
    finally:
        for proc in loop.LOOP_CHILDREN:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    echo, servo = split['echo'], split['servo']
    total = echo['served'] + servo['served']
    assert total > 2000                                   # ~3 s of 1 kHz states in the window
    assert 0.4 < echo['served'] / total < 0.6             # 12 segments of 0.25 s, half each
    for figures in (echo, servo):
        # most states answered in time even on a busy CI machine, with latency samples of their own
        assert figures['missed'] < 0.5 * figures['checked'] and figures['latency_ns'].size > 0.5 * figures['checked']
        assert 0 < np.median(figures['latency_ns']) < MS
        assert figures['cpu_us'] > 0 and np.isfinite(figures['steal_us'])
    assert echo['idle_commands'] == 0 and servo['idle_commands'] > 10     # 200 Hz while it waits
