"""Issue 14 item 10: a foreign node on the demo's domain must not silently change the paper's numbers.

A second trajectory_planner (the config's 10 s period against the demo's 4 s) changed trial II's
MSE from 13.5 to 17.5 mm^2 without a word. Now the demo runs on an isolated domain unless one is
asked for, and fails (exit 2) when any process outside the run publishes on its topics.
"""

import json

import pytest

from graph_util import Probe, spawn_node
from proc_util import fresh_domain, make_env, stop
from vsa_cubebot_control.transport import QoS
from vsa_cubebot_control.transport.messages import JointTrajectory

pytestmark = [pytest.mark.integration, pytest.mark.slow]
EQ = '/circle/equilibrium_trajectory'


@pytest.fixture
def foreign_planner():
    """A trajectory_planner with the config's 10 s period, on a domain of its own, its plan latched."""
    domain = fresh_domain(1, 100)          # the demo's isolated domains are 101..200
    proc = spawn_node(make_env(domain), 'trajectory_planner')
    probe = Probe(domain)
    try:
        probe.listen(JointTrajectory, EQ, QoS.PLAN)
        assert probe.wait(lambda: probe.count(EQ) > 0, 60), 'the foreign planner published no plan'
        yield domain, proc
    finally:
        probe.close()
        stop(proc)


def test_demo_on_a_domain_with_a_foreign_planner_fails_loudly(run_cli, tmp_path, foreign_planner):
    domain, proc = foreign_planner
    out = tmp_path / 'out'
    r = run_cli('demo', '--out', out, '--domain-id', domain, '--sweep', '', timeout=180)
    assert r.returncode == 2, r.stderr[-3000:]
    line = r.stderr.strip().splitlines()[-1]
    assert 'outside this run publish' in line and EQ in line and f'pid {proc.pid}' in line, line
    assert 'Traceback' not in r.stderr
    assert not (out / 'report.json').exists()


def test_demo_does_not_join_ros_domain_id_and_keeps_its_own_period(run_cli, tmp_path, foreign_planner):
    from vsa_cubebot_control.bags.reader import BagReader
    from vsa_cubebot_control.transport import messages as msgs
    domain, _ = foreign_planner
    out = tmp_path / 'out'
    r = run_cli('demo', '--out', out, '--sweep', '', env={'ROS_DOMAIN_ID': str(domain)}, timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    assert f'not joining $ROS_DOMAIN_ID={domain}' in r.stderr
    report = json.loads((out / 'report.json').read_text())
    assert report['ros_domain_id'] != domain and 101 <= report['ros_domain_id'] <= 200
    for trial in report['trials']:
        plans = [msgs.deserialize('trajectory_msgs/msg/JointTrajectory', m.data)
                 for m in BagReader(trial['bag']).messages(topics=[EQ])]
        assert plans, trial['name']
        for plan in plans:                                   # one 4 s circle (the demo's), never the 10 s one
            last = plan.points[-1].time_from_start
            assert 3.5 < last.sec + last.nanosec * 1e-9 < 4.0, trial['name']
