"""Issue 18 wiring: `stiffness_optimizer` parameter `objective`, `vsa-cubebot plan --objective`."""

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from graph_util import ParamClient, Probe, spawn_node, wait_ready
from proc_util import fresh_domain, make_env, stop
from vsa_cubebot_control.design_setup import load_design_config, load_drawing_model
from vsa_cubebot_control.nodes._joint_names import shaft_names, stiffness_names
from vsa_cubebot_control.nodes._trajectory_msgs import parse_trajectory, trajectory_msg
from vsa_cubebot_control.stiffness.drawing_error import drawing_error, solve_drawing_error_reference
from vsa_cubebot_control.stiffness.trajectory import drawing_geometry_along
from vsa_cubebot_control.transport import QoS
from vsa_cubebot_control.transport.messages import JointTrajectory

DOMAIN = fresh_domain()
EQ, STIFF = '/circle/equilibrium_trajectory', '/circle/stiffness_trajectory'


def _plan(*extra):
    out = subprocess.run([sys.executable, '-m', 'vsa_cubebot_control.cli', 'plan', '--json', '--points', '16', *extra],
                         capture_output=True, text=True, timeout=120, env=make_env(DOMAIN))
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def _phi(q, x):
    cfg = load_design_config()
    m = load_drawing_model()
    geom = drawing_geometry_along(cfg.chain, np.asarray(q), cfg.task.normal, m.pen_radius, m.links, m.gravity,
                                  m.spring_a)
    return geom, m.loads, drawing_error(np.asarray(x), geom, m.loads)


def test_plan_objective_drawing_error_differs_and_is_optimal():
    a = _plan()
    b = _plan('--objective', 'drawing_error')
    assert a['design']['objective'] == 'sec_beta' and b['design']['objective'] == 'drawing_error'
    assert b['units']['cost'].startswith('m^2')
    q = [p['q'] for p in b['points']]
    assert np.allclose(q, [p['q'] for p in a['points']])
    xa = np.array([p['stiffness'] for p in a['points']])
    xb = np.array([p['stiffness'] for p in b['points']])
    assert np.abs(xa - xb).max() > 1.0          # joint 4 moves to the bound
    geom, loads, fb = _phi(q, xb)
    _, _, fa = _phi(q, xa)
    assert np.all(fb < fa)                       # better for the drawing error at every point
    lo, hi = np.array(b['bounds']['lower']), np.array(b['bounds']['upper'])
    from vsa_cubebot_control.stiffness.joint import StiffnessBounds
    ref = solve_drawing_error_reference(geom, loads, StiffnessBounds(lo, hi), starts=4)
    assert np.all(fb <= drawing_error(ref, geom, loads) * (1 + 1e-9))
    np.testing.assert_allclose([p['cost'] for p in b['points']], fb, rtol=1e-9)
    # presets follow the new stiffness (stiffer joint 4 -> larger preset)
    pa = np.array([p['preset'] for p in a['points']])
    pb = np.array([p['preset'] for p in b['points']])
    assert np.all(pb[:, 3] >= pa[:, 3] - 1e-12) and np.any(pb[:, 3] > pa[:, 3] + 1e-3)


def test_plan_bad_objective_exits_2():
    out = subprocess.run([sys.executable, '-m', 'vsa_cubebot_control.cli', 'plan', '--objective', 'fastest'],
                         capture_output=True, text=True, timeout=60, env=make_env(DOMAIN))
    assert out.returncode == 2 and 'objective' in out.stderr


@pytest.mark.integration
def test_optimizer_objective_parameter_accepted_and_rejected():
    env = make_env(DOMAIN)
    bad = spawn_node(env, 'stiffness_optimizer', 'objective:=fastest')
    assert _exited(bad, 60), 'a node with an unknown objective must exit'
    code, _, err = stop(bad)
    assert code == 2 and 'objective' in err, err[-1500:]
    opt = spawn_node(env, 'stiffness_optimizer', 'objective:=drawing_error')
    probe = Probe(DOMAIN)
    try:
        wait_ready(opt, 60)
        probe.listen(JointTrajectory, STIFF, QoS.PLAN)
        pub = probe.t.create_publisher(JointTrajectory, EQ, QoS.PLAN)
        design = _plan()
        q = np.array([p['q'] for p in design['points']])
        t = np.array([p['t'] for p in design['points']])
        pub.publish(trajectory_msg(shaft_names(), t, q))
        assert probe.wait(lambda: probe.count(STIFF) >= 1, 60)
        _, v = parse_trajectory(probe.msgs[STIFF][-1], shaft_names() + stiffness_names())
        x_de = v[:, 4:]
        np.testing.assert_allclose(x_de, [p['stiffness'] for p in _plan('--objective', 'drawing_error')['points']],
                                   atol=1e-9)
        client = ParamClient(DOMAIN, '/stiffness_optimizer')
        ok, reason = client.set('objective', 'fastest', 'string', timeout=90)
        assert not ok and 'sec_beta | drawing_error' in reason, reason
        assert client.set('world_config', 'x.yaml', 'string', timeout=90)[0] is False
        assert client.set('objective', 'sec_beta', 'string', timeout=90) == (True, '')
        assert probe.wait(lambda: probe.count(STIFF) >= 2, 60)
        _, v2 = parse_trajectory(probe.msgs[STIFF][-1], shaft_names() + stiffness_names())
        np.testing.assert_allclose(v2[:, 4:], [p['stiffness'] for p in design['points']], atol=1e-9)
        assert opt.poll() is None
    finally:
        probe.close()
        code, _, err = stop(opt)
    assert code == 0 and 'Traceback' not in err, err[-2000:]


def _exited(proc, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            return True
        time.sleep(0.1)
    return False
