"""Offline analysis on synthetic bags built from known signals (expected values analytic)."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from vsa_cubebot_control.analysis.bag_analysis import analyze_bag
from vsa_cubebot_control.bags.writer import McapBagWriter, write_bag
from vsa_cubebot_control.metrics.drawing import drawing_metrics
from vsa_cubebot_control.transport import messages as m
from proc_util import fresh_domain

REPO = Path(__file__).resolve().parent.parent
RADIUS, OFFSET, CENTER = 0.05, 0.0015, np.array([0.25, 0.0, 0.1])


def _stamp(t):
    ns = int(round(t * 1e9))
    return m.Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _header(t, frame='base_link'):
    return m.Header(stamp=_stamp(t), frame_id=frame)


def drawing_records(duration=10.0, rate=200.0, seed=3):
    """A drawing run: tip 1.5 mm outside the circle, wavy in z; contact 2..8 s; 3 N normal force."""
    rng = np.random.default_rng(seed)
    sim0, wall0 = 100.0, 1_700_000_000.0
    path = m.Path(header=_header(sim0), poses=[
        m.PoseStamped(header=m.Header(stamp=_stamp(k * 0.01)),
                      pose=m.Pose(position=m.Point(x=float(CENTER[0] + RADIUS * math.cos(a)),
                                                   y=float(CENTER[1] + RADIUS * math.sin(a)),
                                                   z=float(CENTER[2]))))
        for k, a in enumerate(np.linspace(0, 2 * np.pi, 1000, endpoint=False))])
    records = [('/circle/desired_path', path, int(wall0 * 1e9))]
    t = np.arange(0, duration, 1 / rate)
    arrays = {'t': t, 'tips': [], 'forces': [], 'contact': []}
    for k, tk in enumerate(t):
        wall = int((wall0 + 0.5 + tk + rng.uniform(0, 2e-3)) * 1e9)  # jittery receive times
        a = 2 * np.pi * tk / 5.0 - 0.3  # lagging behind: timing must not matter
        tip = CENTER + [(RADIUS + OFFSET) * math.cos(a), (RADIUS + OFFSET) * math.sin(a), 0.002 * math.sin(9 * tk)]
        touching = 2.0 <= tk < 8.0
        force = [0.8, -0.6, 3.0 if touching else 0.0]
        if k == 1000:
            force[2] = 7.0
        arrays['tips'].append(tip)
        arrays['forces'].append(force)
        arrays['contact'].append(touching)
        records.append(('/vsa_cube_sim/pen_tip', m.PointStamped(
            header=_header(sim0 + tk), point=m.Point(x=tip[0], y=tip[1], z=tip[2])), wall))
        records.append(('/vsa_cube_sim/contact_wrench', m.WrenchStamped(
            header=_header(sim0 + tk), wrench=m.Wrench(force=m.Vector3(x=force[0], y=force[1], z=force[2]))), wall + 1000))
        if k % 2 == 0:
            records.append(('/vsa_cube_sim/in_contact', m.Bool(data=touching), wall + 2000))
    return records, arrays, path


@pytest.fixture(scope='module')
def drawing_bag(tmp_path_factory):
    records, arrays, path = drawing_records()
    bag = write_bag(tmp_path_factory.mktemp('draw') / 'soft.mcap', records, chunk_size=16 * 1024)
    return bag, arrays, path


def test_drawing_metrics_from_bag_match_analytic_values(drawing_bag, tmp_path):
    bag, arrays, _ = drawing_bag
    result = analyze_bag(bag, plots_dir=tmp_path)
    d = result.results['drawing']
    assert d['mse_mm2'] == pytest.approx((OFFSET * 1e3) ** 2, rel=2e-3)
    assert d['contact_share'] == pytest.approx(0.6, abs=0.005)
    assert d['peak_force_n'] == pytest.approx(7.0)
    assert d['mean_force_n'] == pytest.approx((3.0 * 1199 + 7.0) / 1200, rel=1e-6)
    assert abs(d['plane_normal'][2]) == pytest.approx(1.0)
    assert len(result.plots) == 3 + 0 and all(Path(p).stat().st_size > 1000 for p in result.plots)


def test_analysis_equals_metric_function_on_the_same_arrays(drawing_bag):
    """What the demo does (drawing_metrics on its own arrays) equals analyze on its bag."""
    bag, arrays, path = drawing_bag
    points = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in path.poses])
    t = arrays['t']
    direct = drawing_metrics(t, np.array(arrays['tips']), points, [0, 0, 1],
                             contact_times=t[::2], in_contact=np.array(arrays['contact'])[::2],
                             force_times=t, contact_forces=np.array(arrays['forces']))
    entry = analyze_bag(bag).to_json()
    for key, value in direct.report_fields().items():
        assert entry[key] == pytest.approx(value, rel=1e-9, abs=1e-12)


def test_cli_json_has_report_fields(drawing_bag, run_cli, tmp_path):
    bag, _, _ = drawing_bag
    result = run_cli('analyze', bag, '--json', '--plots', tmp_path / 'plots')
    assert result.returncode == 0, result.stderr
    entry = json.loads(result.stdout)
    for key in ('name', 'mse_mm2', 'contact_share', 'peak_force_n', 'mean_force_n', 'bag',
                'messages_read', 'messages_lost'):
        assert key in entry
    assert entry['name'] == 'soft' and entry['messages_lost'] == 0
    assert entry['messages_read'] == 1 + 2000 + 2000 + 1000
    assert sorted(p.name for p in (tmp_path / 'plots').iterdir()) == [
        'soft_drawing_error.png', 'soft_drawing_force.png', 'soft_drawing_path.png']
    text = run_cli('analyze', bag)
    assert text.returncode == 0 and 'mse' in text.stdout and 'steps: not analysed, missing' in text.stdout


def test_truncated_drawing_bag_is_analysed_partially(drawing_bag, tmp_path, run_cli):
    bag, _, _ = drawing_bag
    cut = tmp_path / 'soft_cut.mcap'
    data = bag.read_bytes()
    cut.write_bytes(data[:int(len(data) * 0.6)])
    result = run_cli('analyze', cut, '--json')
    assert result.returncode == 0, result.stderr
    entry = json.loads(result.stdout)
    assert 0 < entry['messages_read'] < 5001
    assert entry['details']['read']['truncated']
    assert entry['details']['read']['truncated_after_s'] is not None
    assert entry['mse_mm2'] == pytest.approx((OFFSET * 1e3) ** 2, rel=5e-3)  # the shape is the same
    text = run_cli('analyze', cut)
    assert 'truncated' in text.stdout


def test_time_window_selects_part_of_the_run(drawing_bag, run_cli):
    bag, _, _ = drawing_bag
    whole = analyze_bag(bag)
    part = analyze_bag(bag, start_s=3.0, end_s=6.0)
    assert part.read['messages_read'] == whole.read['messages_read']  # the report covers the file
    tips = [t for t in part.topics if t['topic'] == '/vsa_cube_sim/pen_tip'][0]
    assert tips['messages_read'] == pytest.approx(600, abs=3)  # 3 s at 200 Hz
    assert part.results['drawing']['contact_share'] == pytest.approx(1.0)  # 3..6 s: all in contact
    bad = run_cli('analyze', bag, '--start', '5', '--end', '2')
    assert bad.returncode == 2 and '--end' in bad.stderr


def _pose(t, p, q=(0.0, 0.0, 0.0, 1.0)):
    return m.PoseStamped(header=_header(t), pose=m.Pose(
        position=m.Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
        orientation=m.Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))))


def test_step_response_from_bag(tmp_path):
    zeta, wn, step = 0.5, 2 * np.pi * 2.0, 0.025
    base = np.array([0.5, 0.1, 0.6])
    t0 = 50.0
    records = [('/cartesian_stiffness_servo/target_pose', _pose(0, base), int(t0 * 1e9)),
               ('/cartesian_stiffness_servo/target_pose', _pose(0, base + [0, 0, step]), int((t0 + 1.0) * 1e9))]
    wd = wn * math.sqrt(1 - zeta ** 2)
    for k in range(int(6.0 * 500)):
        t = k / 500.0
        tau = t - 1.0
        z = 0.0 if tau < 0 else step * (1 - math.exp(-zeta * wn * tau) * math.sin(wd * tau + math.acos(zeta)) / math.sqrt(1 - zeta ** 2))
        records.append(('/cartesian_stiffness_servo/current_pose', _pose(t, base + [0, 0, z]), int((t0 + t) * 1e9) + 1))
    records.sort(key=lambda r: r[2])
    bag = write_bag(tmp_path / 'step.mcap', records)
    result = analyze_bag(bag, plots_dir=tmp_path)
    (s,) = result.results['steps']
    assert s['axis'] == 'z' and s['step_m'] == pytest.approx(step)
    assert s['overshoot'] == pytest.approx(math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2)), rel=0.02)
    assert abs(s['steady_state_error']) < 1e-4
    assert s['start_s'] == pytest.approx(1.0, abs=1e-6)
    assert 'drawing' in result.missing and any('step_1' in p for p in result.plots)


def test_static_stiffness_from_pedestal_bag(tmp_path):
    from vsa_cubebot_control.metrics.stiffness_fit import nist_offsets
    rng = np.random.default_rng(11)
    k_true = np.diag([5000.0, 5200.0, 4800.0, 300.0, 320.0, 350.0])
    k_true[0, 1] = k_true[1, 0] = 150.0
    nominal_pose = np.array([0.6, 0.0, 0.4])
    offsets = nist_offsets(0.015, 0.04)
    records, t = [], 10.0
    stiffness = m.Float64MultiArray(data=[5000.0, 5000.0, 5000.0, 300.0, 300.0, 300.0])
    records.append(('/cartesian_stiffness_servo/target_stiffness', stiffness, int(t * 1e9)))
    bias = np.array([1.0, -2.0, -30.0, 0.5, 0.2, -0.1])  # tool weight
    for off in offsets:
        for command in (np.zeros(6), off):  # nominal reading before each offset
            angle = np.linalg.norm(command[3:])
            axis = command[3:] / angle if angle > 0 else np.array([1.0, 0, 0])
            q = np.concatenate([axis * math.sin(angle / 2), [math.cos(angle / 2)]])
            records.append(('/cartesian_stiffness_servo/target_pose', _pose(t, nominal_pose + command[:3], q), int(t * 1e9) + 1))
            for k in range(50):
                tk = t + 0.01 * (k + 1)
                drift = 0.01 * (tk - 10.0)
                w = bias + drift - k_true @ command + rng.normal(scale=1e-3, size=6)
                records.append(('/ft_sensor/wrench', m.WrenchStamped(header=_header(tk), wrench=m.Wrench(
                    force=m.Vector3(x=w[0], y=w[1], z=w[2]), torque=m.Vector3(x=w[3], y=w[4], z=w[5]))), int(tk * 1e9)))
            t += 0.6
    bag = write_bag(tmp_path / 'pedestal.mcap', records)
    result = analyze_bag(bag, plots_dir=tmp_path / 'plots')
    assert [Path(p).name for p in result.plots] == ['pedestal_stiffness.png']
    assert (tmp_path / 'plots' / 'pedestal_stiffness.png').stat().st_size > 1000
    st = result.results['static_stiffness']
    fitted = np.array(st['stiffness_matrix'])
    # rotation offsets: small-angle rotation vector equals the commanded angle exactly
    np.testing.assert_allclose(fitted, k_true, rtol=2e-3, atol=2.0)
    assert st['samples'] == 12 and st['nominal_subtracted']
    assert st['ratio_to_desired'][1] == pytest.approx(5200 / 5000, rel=2e-3)
    assert 'steps' not in result.results


def test_joint_states_only_and_nothing_to_analyse(tmp_path, run_cli):
    names = [f'cube{i}_shaft_joint' for i in range(1, 5)]
    records = [('/joint_states', m.JointState(header=_header(k * 0.001), name=names,
                                              position=[0.1 * i + 1e-4 * k for i in range(4)],
                                              velocity=[0.0] * 4, effort=[0.0] * 4), 1_000_000 * k + 5)
               for k in range(3000)]
    bag = write_bag(tmp_path / 'js.mcap', records)
    result = analyze_bag(bag, plots_dir=tmp_path / 'plots')
    assert [Path(p).name for p in result.plots] == ['js_joint_states.png']
    js = result.results['joint_states']
    assert js['messages'] == 3000 and js['rate_hz'] == pytest.approx(1000.0, rel=1e-6)
    assert js['joints']['cube2_shaft_joint']['max'] == pytest.approx(0.1 + 1e-4 * 2999)
    ok = run_cli('analyze', bag)
    assert ok.returncode == 0
    diag = tmp_path / 'diag.mcap'
    with McapBagWriter(diag) as w:
        status = m.DiagnosticArray(header=_header(1.0), status=[m.DiagnosticStatus(level=0, name='x')])
        ros = 'diagnostic_msgs/msg/DiagnosticArray'
        w.add_topic('/diagnostics', ros, m.schema_text(ros))
        w.write('/diagnostics', m.serialize(status), 1000)
        w.add_topic('/custom', 'my_pkg/msg/Thing', 'int32 value\n')
        w.write('/custom', b'\x00\x01\x00\x00\x07\x00\x00\x00', 2000)
    nothing = run_cli('analyze', diag)
    assert nothing.returncode == 2
    assert '/vsa_cube_sim/pen_tip' in nothing.stdout and 'missing' in nothing.stdout
    assert 'skipped /custom [my_pkg/msg/Thing]: unknown type' in nothing.stdout
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'\x00' * 100)
    bad = run_cli('analyze', junk)
    assert bad.returncode == 2 and 'not an MCAP file' in bad.stderr


GRAPH_DEMO = (REPO / 'vsa_cubebot_control' / 'experiments' / 'graph_demo.py').is_file()


def _offline_demo(out: Path) -> dict:
    """Without the node-graph demo (not merged yet): the same three trials through the cores
    (experiments/drawing_trials.py), their bags written as vsa_cube_sim and trajectory_planner
    publish them, and a report.json whose numbers come from the trial arrays (not from a bag)."""
    from vsa_cubebot_control.experiments.drawing_trials import load_setup, run_trial
    setup = load_setup(laps=1)
    period = setup.period
    trials = []
    for name in ('I', 'II', 'III'):
        run = run_trial(setup, name, laps=1)
        points = setup.design.positions
        path = m.Path(header=_header(0.0), poses=[
            m.PoseStamped(header=m.Header(stamp=_stamp(period * k / len(points))),
                          pose=m.Pose(position=m.Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))))
            for k, p in enumerate(points)])
        wall0 = 1_700_000_000_000_000_000
        records = [('/circle/desired_path', path, wall0)]
        for t, tip, f, c in zip(run.times, run.tips, run.forces, run.in_contact):
            wall = wall0 + int(round((0.3 + t) * 1e9))
            records.append(('/vsa_cube_sim/pen_tip', m.PointStamped(
                header=_header(t), point=m.Point(x=float(tip[0]), y=float(tip[1]), z=float(tip[2]))), wall))
            records.append(('/vsa_cube_sim/contact_wrench', m.WrenchStamped(header=_header(t), wrench=m.Wrench(
                force=m.Vector3(x=float(f[0]), y=float(f[1]), z=float(f[2])))), wall + 1))
            records.append(('/vsa_cube_sim/in_contact', m.Bool(data=bool(c)), wall + 2))
        bag = write_bag(out / f'{name}.mcap', records, chunk_size=64 * 1024)
        trials.append(dict(run.metrics.report_fields(), name=name, bag=str(bag)))
    return {'trials': trials, 'source': 'offline'}


@pytest.fixture(scope='module')
def demo_report(tmp_path_factory):
    """The demo's report.json and bags, produced here (never a pre-existing out/ folder)."""
    import subprocess
    import sys
    out = tmp_path_factory.mktemp('demo')
    if not GRAPH_DEMO:
        return _offline_demo(out)
    domain = str(fresh_domain(101, 200))
    done = subprocess.run([sys.executable, '-m', 'vsa_cubebot_control.cli', 'demo', '--out', str(out),
                           '--sweep', '', '--domain-id', domain], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads((out / 'report.json').read_text())
    return dict(report, source='graph')


@pytest.mark.slow
def test_analyze_reproduces_the_demo_report(demo_report, run_cli):
    trials = demo_report['trials']
    assert len(trials) == (4 if demo_report['source'] == 'graph' else 3), trials  # the graph demo adds IV
    for trial in trials:
        bag = Path(trial['bag'])
        assert bag.is_file(), bag
        result = run_cli('analyze', bag, '--json', '--name', trial['name'])
        assert result.returncode == 0, result.stderr
        entry = json.loads(result.stdout)
        assert entry['messages_lost'] == 0 and entry['name'] == trial['name']
        assert entry['messages_read'] > 1000
        assert set(trial) <= set(entry), set(trial) - set(entry)  # the report's field names
        for key in ('mse_mm2', 'contact_share', 'peak_force_n', 'mean_force_n'):
            assert entry[key] == pytest.approx(trial[key], rel=1e-6, abs=1e-9), (demo_report['source'], trial['name'], key)
    # the trials differ (seed 000's ordering): a constant answer could not pass
    mse = [t['mse_mm2'] for t in trials]
    assert mse[2] < mse[0] < mse[1], mse
    if len(mse) == 4:
        assert mse[3] < mse[2], mse  # IV (drawing-error objective) below III
