"""Graph integration, planning stages: real node processes on the dds backend (random domain).

Late joiners get the plan; re-plan on a parameter change; an unreachable circle publishes nothing
new and keeps the last plan; NaN / wrong-length / wrong-name input to each stage is rejected
with a diagnostic and never forwarded; stiffness outside the datasheet range is clamped + WARN.
"""

import math
import time

import numpy as np
import pytest

from graph_util import ParamClient, Probe, domain_fixtures, spawn_node, wait_ready
from proc_util import fresh_domain, stop
from vsa_cubebot_control.nodes._joint_names import preset_names, shaft_names, stiffness_names
from vsa_cubebot_control.nodes._trajectory_msgs import parse_trajectory, trajectory_msg
from vsa_cubebot_control.transport import QoS
from vsa_cubebot_control.transport.messages import JointTrajectory, Path

pytestmark = pytest.mark.integration

DOMAIN = fresh_domain()
EQ, STIFF, PRESET = '/circle/equilibrium_trajectory', '/circle/stiffness_trajectory', '/circle/preset_trajectory'


env, probe = domain_fixtures(DOMAIN)


def radius_mm(path: Path) -> float:
    pts = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in path.poses])
    return float(np.linalg.norm(pts - pts.mean(axis=0), axis=1).mean() * 1e3)


@pytest.mark.slow
def test_late_joiner_gets_the_plan_and_replans_on_parameter_change(env, probe):
    planner = spawn_node(env, 'trajectory_planner')
    try:
        wait_ready(planner)
        time.sleep(0.5)  # the plan is out before anyone listens
        probe.listen(JointTrajectory, EQ, QoS.PLAN)
        probe.listen(Path, '/circle/desired_path', QoS.PLAN)
        probe.listen_diagnostics()
        assert probe.wait(lambda: probe.count(EQ) and probe.count('/circle/desired_path'), 15)
        t, q = parse_trajectory(probe.msgs[EQ][0], shaft_names())
        assert q.shape == (100, 4) and math.isclose(t[-1], 9.9, rel_tol=1e-9)  # 100 points over 10 s
        assert abs(radius_mm(probe.msgs['/circle/desired_path'][0]) - 45.0) < 1e-6  # seed 000: r = 45 mm

        client = ParamClient(DOMAIN, '/trajectory_planner')  # over the node's rcl parameter services
        assert client.set('circle.radius_mm', 40.0, 'double') == (True, '')
        assert probe.wait(lambda: probe.count('/circle/desired_path') >= 2 and probe.count(EQ) >= 2, 15)
        assert abs(radius_mm(probe.msgs['/circle/desired_path'][-1]) - 40.0) < 1e-6

        # unreachable: 400 mm radius is beyond the 330 mm reach -> refused, nothing new published
        n_before = probe.count(EQ)
        ok, reason = client.set('circle.radius_mm', 400.0, 'double')
        assert not ok and 'reach' in reason, reason
        assert probe.wait(lambda: any(s.level == 2 and 'no new plan' in s.message
                                      for s in probe.diag.get('trajectory_planner: plan', [])), 5)
        probe.wait(lambda: False, 1.0)
        assert probe.count(EQ) == n_before
        # a new late joiner still gets the last good plan (r = 40 mm)
        late = Probe(DOMAIN, 'late')
        try:
            late.listen(Path, '/circle/desired_path', QoS.PLAN)
            assert late.wait(lambda: late.count('/circle/desired_path'), 10)
            assert abs(radius_mm(late.msgs['/circle/desired_path'][-1]) - 40.0) < 1e-6
        finally:
            late.close()
    finally:
        code, _, err = stop(planner)
    assert code == 0, err[-2000:]
    assert 'no new plan' in err and 'Traceback' not in err


def _good_eq(n=20):
    t = np.arange(n) * 0.5
    q = np.column_stack([0.1 * np.sin(t), 1.2 + 0.05 * np.cos(t), -1.6 + 0.0 * t, -1.7 + 0.1 * np.sin(t)])  # within the modules' limits
    return t, q


@pytest.mark.slow
def test_optimizer_and_lookup_reject_bad_input_and_clamp(env, probe):
    opt = spawn_node(env, 'stiffness_optimizer')
    look = spawn_node(env, 'preset_lookup')
    try:
        wait_ready(opt)
        wait_ready(look)
        probe.listen(JointTrajectory, STIFF, QoS.PLAN)
        probe.listen(JointTrajectory, PRESET, QoS.PLAN)
        probe.listen_diagnostics()
        pub = probe.t.create_publisher(JointTrajectory, EQ, QoS.PLAN)
        t, q = _good_eq()
        pub.publish(trajectory_msg(shaft_names(), t, q))
        assert probe.wait(lambda: probe.count(STIFF) and probe.count(PRESET), 20)
        _, v = parse_trajectory(probe.msgs[STIFF][-1], shaft_names() + stiffness_names())
        assert np.allclose(v[:, :4], q)
        assert np.all(v[:, 4:] >= 3.35 - 1e-9) and np.all(v[:, 4:] <= 11.59 + 1e-9)  # seed 000 bounds
        good_stiff, good_preset = probe.count(STIFF), probe.count(PRESET)

        bad_nan = trajectory_msg(shaft_names(), t, q)
        bad_nan.points[3].positions[1] = float('nan')
        bad_len = trajectory_msg(shaft_names(), t, q)
        bad_len.points[2].positions = bad_len.points[2].positions[:3]
        bad_names = trajectory_msg(['a', 'b', 'c', 'd'], t, q)
        for bad, word in ((bad_nan, 'finite'), (bad_len, 'positions'), (bad_names, 'joint_names')):
            pub.publish(bad)
            assert probe.wait(lambda: (s := probe.last_diag('stiffness_optimizer: stiffness')) is not None
                              and s.level == 2 and word in s.message, 10), word
        # the lookup: NaN stiffness rejected, out-of-range stiffness clamped with a WARN
        spub = probe.t.create_publisher(JointTrajectory, STIFF, QoS.PLAN)
        k = np.full((len(t), 4), 5.0)
        k[4, 2] = 20.0  # above the usable 11.59 Nm/rad
        spub.publish(trajectory_msg(shaft_names() + stiffness_names(), t, np.hstack([q, k])))
        assert probe.wait(lambda: probe.count(PRESET) > good_preset, 10)
        s = probe.last_diag('preset_lookup: presets')
        assert probe.wait(lambda: probe.last_diag('preset_lookup: presets').level == 1, 5)
        assert 'clamped' in probe.last_diag('preset_lookup: presets').message
        _, pv = parse_trajectory(probe.msgs[PRESET][-1], shaft_names() + preset_names())
        assert pv[4, 6] == pytest.approx(pv[:, 4:].max())  # the clamped one sits at the top preset
        assert pv[:, 4:].max() <= 4000 * math.pi / 16384 + 1e-12  # within the firmware preset limit
        n_preset = probe.count(PRESET)
        k[5, 0] = float('nan')
        spub.publish(trajectory_msg(shaft_names() + stiffness_names(), t, np.hstack([q, k])))
        assert probe.wait(lambda: probe.last_diag('preset_lookup: presets').level == 2, 10)
        probe.wait(lambda: False, 0.5)
        assert probe.count(PRESET) == n_preset  # nothing forwarded
        assert probe.count(STIFF) >= good_stiff
        assert opt.poll() is None and look.poll() is None
    finally:
        c1, _, e1 = stop(opt)
        c2, _, e2 = stop(look)
    assert c1 == 0 and c2 == 0, e1[-1500:] + e2[-1500:]
    assert 'rejected equilibrium trajectory' in e1 and 'Traceback' not in e1 + e2


@pytest.mark.slow
def test_unreachable_circle_at_start_publishes_nothing_and_keeps_running(env, probe):
    planner = spawn_node(env, 'trajectory_planner', 'circle.centre_mm:=[265.0, 30.0, 0.0]')  # plane off the shoulder
    try:
        early = ''.join(wait_ready(planner))
        probe.listen(JointTrajectory, EQ, QoS.PLAN)
        probe.listen_diagnostics()
        assert probe.wait(lambda: (s := probe.last_diag('trajectory_planner: plan')) is not None
                          and s.level == 2 and 'no new plan' in s.message, 15)
        probe.wait(lambda: False, 1.0)
        assert probe.count(EQ) == 0 and planner.poll() is None
    finally:
        code, _, err = stop(planner)
    assert code == 0 and 'drawing plane is 30 mm from the shoulder' in early + err, early + err[-2000:]
