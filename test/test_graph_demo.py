"""`vsa-cubebot demo` (= `make demo`): the real demo, with its defaults, into a tmp dir (slow, ~15 s).

The checks derive the paper's findings from the numbers of that run (report.json), not from
numbers copied from an earlier run: seed 000 sec. V / Figs. 8, 11, 12 say that at the same
reference height the optimised trial draws closest while keeping contact, all-stiff skims or
pushes hard, all-soft is deformed, and (sweep) all-stiff skims when high and pushes when lowered.
"""

import json
import math
import os
import random
import re

import numpy as np
import pytest

from vsa_cubebot_control.bags import extract
from vsa_cubebot_control.bags.reader import BagReader
from proc_util import fresh_domain

pytestmark = pytest.mark.integration

PNG = b'\x89PNG\r\n\x1a\n'
FIELDS = {'name', 'mse_mm2', 'contact_share', 'peak_force_n', 'mean_force_n', 'bag'}


def _domain():
    return str(fresh_domain())


@pytest.fixture(scope='module')
def demo(tmp_path_factory):
    """One run of ``vsa-cubebot demo --out DIR`` with every other option at its default."""
    import subprocess
    import sys
    out = tmp_path_factory.mktemp('demo') / 'out'
    env = dict(os.environ, ROS_DOMAIN_ID=_domain(), PYTHONUNBUFFERED='1')
    r = subprocess.run([sys.executable, '-m', 'vsa_cubebot_control.cli', 'demo', '--out', str(out)],
                       capture_output=True, text=True, env=env, timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    return out, r, json.loads((out / 'report.json').read_text())


@pytest.mark.slow
def test_demo_report_fields_ranges_bags_and_wall_time(demo):
    out, r, report = demo
    assert [t['name'] for t in report['trials']] == ['stiff', 'soft', 'optimal', 'drawing_error']
    for t in report['trials']:
        assert set(t) == FIELDS
        assert 0.0 <= t['contact_share'] <= 1.0
        assert math.isfinite(t['mse_mm2']) and t['mse_mm2'] >= 0.0
        assert 0.0 <= t['mean_force_n'] <= t['peak_force_n'] < 50.0
        bag = BagReader(t['bag'])
        topics = bag.topics()
        for topic in ('/vsa_cube_sim/pen_tip', '/circle/desired_path', '/vsa_cubes/command', '/joint_states',
                      '/vsa_cube_sim/contact_wrench', '/vsa_cube_sim/in_contact', '/vsa_cube_sim/measurements',
                      '/circle/preset_trajectory', '/diagnostics'):
            assert topic in topics, topic
        # the bridge's default 200 Hz, in sim time, over the whole 4 s circle
        data = [m.data for m in bag.messages(topics=['/vsa_cubes/command'])]
        stamps = np.sort(extract.header_stamps(data) * 1e-9)
        assert np.median(np.diff(stamps)) == pytest.approx(0.005, abs=1e-6)
        assert stamps[-1] - stamps[0] >= 4.0 - 0.01
        # each bag holds exactly the one 4 s lap from its start (200 Hz): no missed start, no overrun
        tips = extract.header_stamps([m.data for m in bag.messages(topics=['/vsa_cube_sim/pen_tip'])]) * 1e-9
        assert len(tips) == 800 and tips.min() == pytest.approx(0.0, abs=1e-9)
        assert tips.max() == pytest.approx(4.0 - 0.005, abs=1e-6)
        assert abs(sum(1 for _ in bag.messages(topics=['/vsa_cube_sim/in_contact'])) - 800) <= 2
        assert os.path.dirname(t['bag']) == str(out.resolve())
    assert 0.0 < report['wall_s'] < 60.0  # the budget for the whole demo
    assert report['gravity_compensation'] is True and report['period_s'] == 4.0
    # nothing half-written or temporary left behind; files readable like any other file
    assert not [p.name for p in out.iterdir() if p.name.endswith(('.tmp', '.part')) or p.name.startswith('.')]
    umask = os.umask(0)
    os.umask(umask)
    assert (out / 'report.json').stat().st_mode & 0o777 == 0o666 & ~umask
    # the progress bar ran on stderr and reached the end
    assert re.search(r'\[#{30}\] 100 %', r.stderr), r.stderr[-1500:]


@pytest.mark.slow
def test_demo_shows_the_papers_findings_in_its_own_numbers(demo):
    _, r, report = demo
    by = {t['name']: t for t in report['trials']}
    stiff, soft, opt = by['stiff'], by['soft'], by['optimal']
    # III draws closest to the circle among the trials that keep contact, and keeps contact
    assert opt['contact_share'] >= 0.95
    assert all(opt['mse_mm2'] < t['mse_mm2'] for t in (stiff, soft) if t['contact_share'] >= 0.95)
    # II is deformed: clearly worse than III
    assert soft['mse_mm2'] > 1.5 * opt['mse_mm2']
    # I skims (loses contact) or pushes hard at the same reference height
    assert stiff['contact_share'] < 0.95 or stiff['peak_force_n'] > 1.5 * opt['peak_force_n']
    # sweep of trial I: skims when high, pushes when lowered
    rows = sorted(report['sweep_trial_I']['rows'], key=lambda row: row['reference_height_mm'])
    assert [row['reference_height_mm'] for row in rows] == [-11.0, -7.5, -4.0, 0.0, 4.0]  # the --sweep default
    assert report['sweep_trial_I']['error'] is None
    low, high = rows[0], rows[-1]
    assert high['contact_share'] < 0.95 <= low['contact_share']
    assert low['peak_force_n'] > 2 * high['peak_force_n']
    # the graph's trial I and the offline cores at the same reference height draw the same circle
    same = next(row for row in rows if row['reference_height_mm'] == report['reference_height_mm'])
    assert stiff['mse_mm2'] == pytest.approx(same['mse_mm2'], rel=0.02)
    assert stiff['peak_force_n'] == pytest.approx(same['peak_force_n'], rel=0.02)
    shares = [row['contact_share'] for row in rows]
    assert all(a >= b - 1e-9 for a, b in zip(shares, shares[1:]))  # contact never grows as it is raised
    # beyond the paper (issue 18): IV, the optimiser with objective drawing_error, through the graph
    iv, paper = by['drawing_error'], report['paper_pattern']['row']
    assert iv['contact_share'] >= 0.95 and iv['mse_mm2'] <= 0.7 * opt['mse_mm2']
    assert iv['mse_mm2'] == pytest.approx(paper['mse_mm2'], rel=0.02)   # graph vs offline, same stiffness
    assert 'paper: joints 1, 3 min; 2, 4 max [offline]' in r.stdout
    # the printed claims agree with the numbers: every one holds and is marked [yes]
    assert report['claims'] and all(c['holds'] for c in report['claims']), report['claims']
    assert r.stdout.count('[yes]') == len(report['claims']) and '[NO ]' not in r.stdout


@pytest.mark.slow
def test_demo_shows_the_effect_of_gravity_compensation(demo):
    _, r, report = demo
    rows = {row['trial']: row for row in report['gravity_sag_effect']['rows']}
    assert set(rows) == {'I', 'II', 'III'}
    for row in rows.values():
        assert abs(row['compensated_normal_mm']) < 0.01        # holds the planned pose
        assert row['uncompensated_normal_mm'] < -5.0           # sags, downwards (gravity is -y0)
    # softer springs sag more (seed 000: 3.35 Nm/rad vs 11.59 Nm/rad)
    assert rows['II']['uncompensated_normal_mm'] < 2 * rows['I']['uncompensated_normal_mm']
    assert 'Gravity compensation, free arm' in r.stdout and 'sag without [mm]' in r.stdout


@pytest.mark.slow
def test_demo_prints_a_table_and_the_paths_of_its_outputs(demo, run_cli):
    out, r, report = demo
    lines = r.stdout.splitlines()
    header = next(k for k, line in enumerate(lines) if line.startswith('trial') and 'MSE [mm^2]' in line)
    for k, t in enumerate(report['trials']):
        row = lines[header + 2 + k].split()
        mse, contact, peak, mean = map(float, row[-4:])
        assert mse == pytest.approx(t['mse_mm2'], abs=0.006)
        assert contact == pytest.approx(100 * t['contact_share'], abs=0.06)
        assert peak == pytest.approx(t['peak_force_n'], abs=0.006)
        assert mean == pytest.approx(t['mean_force_n'], abs=0.006)
    assert f'report: {out / "report.json"}' in r.stdout
    names = {os.path.basename(f) for f in report['figures']}
    assert names == {'fig11_paths.png', 'fig12_mse.png', 'sweep_trial_I.png'}
    for f in report['figures']:
        assert f'figure: {f}' in r.stdout
        with open(f, 'rb') as fh:
            assert fh.read(8) == PNG
        assert os.path.getsize(f) > 20_000  # a real plot, not an empty canvas
    # the table and `vsa-cubebot analyze` of the same bag agree (one metric definition)
    a = run_cli('analyze', report['trials'][2]['bag'], '--json', timeout=120)
    assert a.returncode == 0, a.stderr[-2000:]
    again = json.loads(a.stdout)
    assert again['mse_mm2'] == pytest.approx(report['trials'][2]['mse_mm2'], rel=1e-12)
    assert again['contact_share'] == pytest.approx(report['trials'][2]['contact_share'], rel=1e-12)


@pytest.mark.parametrize('args, env, word', [
    (['--reference-height', 'nan'], {}, '--reference-height'),
    (['--reference-height', '500'], {}, '-50..50 mm'),
    (['--sweep', '4,x'], {}, '--sweep'),
    (['--period', '0'], {}, '--period'),
    (['--no-offline'], {}, "'' with --no-offline"),          # the default sweep runs offline
    ([], {'ROS_DOMAIN_ID': 'abc'}, 'ROS_DOMAIN_ID'),
])
def test_demo_bad_input_exits_2_before_starting_anything(run_cli, tmp_path, args, env, word):
    out = tmp_path / 'never'
    r = run_cli('demo', '--out', out, *args, env={'ROS_DOMAIN_ID': _domain(), **env}, timeout=60)
    assert r.returncode == 2 and word in r.stderr and 'Traceback' not in r.stderr, r.stderr[-2000:]
    assert not out.exists()


def test_demo_out_that_is_a_file_exits_2(run_cli, tmp_path):
    f = tmp_path / 'a_file'
    f.write_text('keep me')
    for out in (f, f / 'sub'):
        r = run_cli('demo', '--out', out, env={'ROS_DOMAIN_ID': _domain()}, timeout=60)
        assert r.returncode == 2 and '--out' in r.stderr and 'Traceback' not in r.stderr, r.stderr[-2000:]
    assert f.read_text() == 'keep me'


@pytest.mark.slow
def test_demo_ctrl_c_stops_everything_and_leaves_no_partial_files(tmp_path):
    """Ctrl-C (SIGINT to the foreground process group) during trial I: exit 130, every node and
    the offline worker gone, no half-written bag, report or figure."""
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path
    out = tmp_path / 'out'
    env = dict(os.environ, ROS_DOMAIN_ID=_domain(), PYTHONUNBUFFERED='1')
    proc = subprocess.Popen([sys.executable, '-m', 'vsa_cubebot_control.cli', 'demo', '--out', str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    kids = set()
    try:
        deadline = time.monotonic() + 60
        seen = ''
        while 'trial stiff: starting' not in seen and time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line:
                break
            seen += line
        assert 'trial stiff: starting' in seen, seen[-2000:]
        while len(kids) < 6 and time.monotonic() < deadline:  # planner, optimiser, lookup, worker, sim, bridge
            time.sleep(0.05)
            for entry in Path('/proc').iterdir():
                try:
                    if entry.name.isdigit() and int((entry / 'stat').read_text().rsplit(')', 1)[1].split()[1]) == proc.pid:
                        kids.add(int(entry.name))
                except (OSError, ValueError, IndexError):
                    pass
        assert len(kids) >= 6, kids
        time.sleep(0.3)  # inside trial I
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and 'interrupted' in err and 'Traceback' not in err, err[-3000:]
    time.sleep(0.5)
    alive = [pid for pid in kids if Path(f'/proc/{pid}').exists()
             and Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0] != 'Z']
    assert not alive
    left = sorted(p.name for p in out.iterdir()) if out.exists() else []
    assert not [n for n in left if n.endswith(('.part', '.tmp')) or n.startswith('.')], left
    assert 'report.json' not in left


def test_demos_started_together_never_take_the_same_domain():
    """Two demos that probe at the same moment both find a free domain; the claim (a flock held by
    the demo's process) makes the second skip the first's. A claimed domain is skipped, a released
    claim is free again."""
    import subprocess
    import sys
    from vsa_cubebot_control.experiments import graph_demo

    class Order(random.Random):
        def __init__(self, first):
            super().__init__(1)
            self.first = first

        def sample(self, population, k):
            rest = [d for d in population if d != self.first]
            return [self.first] + rest[:k - 1]
    domain = fresh_domain(101, 200)
    holder = subprocess.Popen([sys.executable, '-c', 'import sys, time\n'
                               'from vsa_cubebot_control.experiments import graph_demo as g\n'
                               f'assert g._claim_domain({domain})\nprint("claimed", flush=True)\ntime.sleep(60)'],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == 'claimed'
        other = graph_demo.isolated_domain(rng=Order(domain))
        assert other != domain and 101 <= other <= 200
        graph_demo._DOMAIN_CLAIMS.pop(other).close()
    finally:
        holder.kill()
        holder.wait()
    again = graph_demo.isolated_domain(rng=Order(domain))             # its process is gone: free again
    assert again == domain or graph_demo.other_participants(domain, wait_s=0.4) > 0   # (or another test's there)
    graph_demo._DOMAIN_CLAIMS.pop(again).close()
