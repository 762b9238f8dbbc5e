"""Issue 18 evaluation: the model against the simulator, the conservative option, the robustness runner."""

from dataclasses import replace

import numpy as np
import pytest

from vsa_cubebot_control.design_setup import load_drawing_model
from vsa_cubebot_control.experiments.drawing_robustness import (evaluation_surfaces, goal_checks, run_robustness,
                                                                design_stiffness)
from vsa_cubebot_control.experiments.drawing_trials import load_setup, run_trial
from vsa_cubebot_control.sim.surface import WavySurface
from vsa_cubebot_control.sim.world import build_sim
from vsa_cubebot_control.stiffness.conservative import geometric_stiffness
from vsa_cubebot_control.stiffness.drawing_error import DrawingLoads, effective_joint_stiffness
from vsa_cubebot_control.stiffness.trajectory import (drawing_error_joint_stiffness, drawing_geometry_along,
                                                      mean_contact_force)


@pytest.fixture(scope='module')
def setup():
    return replace(load_setup(laps=1), period=2.0)


@pytest.fixture(scope='module')
def model():
    return load_drawing_model()


def test_normal_force_model_matches_the_simulator_on_a_flat_surface(setup, model):
    """F_n = h / c_nn (effective stiffness with the gravity terms): the simulator's normal force on a
    flat frictionless surface h = 4 mm above the reference, quasi-static, paper's pattern."""
    h = 0.004
    world = replace(setup.world, sim=replace(setup.world.sim, friction=0.0))
    s2 = replace(setup, world=world)
    flat = WavySurface(0.0, 0.0286, h)      # zero waviness: the plane h above the reference
    x = design_stiffness(s2, 'III-paper', model)
    sim = build_sim(world, s2.chain, s2.links, s2.params, s2.plane, surface=flat)
    run = run_trial(s2, 'III-paper', stiffness=x, sim=sim, laps=1)
    d = s2.design
    geom = drawing_geometry_along(s2.chain, d.q, s2.plane.normal, model.pen_radius, model.links, model.gravity,
                                  model.spring_a)
    M = np.linalg.inv(effective_joint_stiffness(x, geom))
    Jn = np.einsum('nki,k->ni', geom.J_load, s2.plane.normal)
    predicted = h / np.einsum('ni,nij,nj->n', Jn, M, Jn)
    # simulator samples at the plan points (steps per point), after the first tenth of the lap
    per = len(run.times) // len(d.t)
    sim_fn = run.normal_force[per - 1::per][: len(d.t)]
    sel = slice(len(d.t) // 10, None)
    np.testing.assert_allclose(sim_fn[sel], predicted[sel], rtol=0.12)
    assert np.mean(np.abs(sim_fn[sel] / predicted[sel] - 1)) < 0.06


def test_mean_contact_force_matches_direct_solve(setup, model):
    d = setup.design
    geom = drawing_geometry_along(setup.chain, d.q[:5], setup.plane.normal, model.pen_radius, model.links,
                                  model.gravity, model.spring_a)
    loads = DrawingLoads(height_mean=0.006, height_std=0.0, slope_std=0.0, friction=0.3)
    x = np.full((5, 4), 6.0)
    F = mean_contact_force(x, geom, loads)
    K = effective_joint_stiffness(x, geom)
    for k in range(5):
        n, v, Jc = geom.normal[k], geom.direction[k], geom.J_load[k]
        b = n - 0.3 * v
        A = np.zeros((5, 5))
        A[:4, :4] = K[k]
        A[:4, 4] = -Jc.T @ b
        A[4, :4] = n @ Jc
        fn = np.linalg.solve(A, np.r_[np.zeros(4), 0.006])[4]
        np.testing.assert_allclose(F[k], fn * b, rtol=1e-10)


def test_conservative_option_is_a_fixed_point(setup, model):
    d = setup.design
    args = (setup.chain, d.q, setup.plane.normal, d.bounds, model.loads, model.pen_radius, model.links,
            model.gravity, model.spring_a)
    plain = drawing_error_joint_stiffness(*args)
    cct = drawing_error_joint_stiffness(*args, conservative=True)
    assert cct.iterations >= 1
    geom = drawing_geometry_along(*args[:3], model.pen_radius, model.links, model.gravity, model.spring_a)
    H = setup.chain.position_jacobian_derivative(d.q)
    g_it = replace(geom, gravity_stiffness=geom.gravity_stiffness - geometric_stiffness(H, cct.contact_force))
    np.testing.assert_allclose(mean_contact_force(cct.stiffness, g_it, model.loads), cct.contact_force, rtol=1e-6)
    # a normal load of ~0.5 N on a 0.3 m arm: the geometric term moves the expected error by < 1 %
    assert np.all(np.abs(cct.expected_error / plain.expected_error - 1) < 0.01)
    assert np.all(np.linalg.norm(cct.contact_force, axis=1) > 0.1)


def test_robustness_runner_small(setup, model):
    surfaces = evaluation_surfaces(placements=2, other_placements=0)
    res = run_robustness(setup, surfaces, designs=('III', 'III-paper', 'IV'), model=model)
    runs = res['runs']
    assert len(runs) == 6
    for name in ('III', 'IV'):
        mse = [r['mse_mm2'] for r in runs if r['design'] == name]
        assert res['table'][name]['all']['mean'] == pytest.approx(np.mean(mse))
        assert res['table'][name]['all']['worst'] == pytest.approx(max(mse))
    iv = [r['mse_mm2'] for r in runs if r['design'] == 'IV']
    paper = [r['mse_mm2'] for r in runs if r['design'] == 'III-paper']
    iii = [r['mse_mm2'] for r in runs if r['design'] == 'III']
    assert iv == paper                      # IV is the paper's pattern for the default circle
    assert max(iv) < min(iii)
    assert res['repeat']['abs_difference_mm2'] == 0.0   # the simulator is deterministic
    assert all(r['contact_share'] >= 0.95 for r in runs)
    goals = {g['goal']: g['holds'] for g in res['goals']}
    assert all(goals.values()), res['goals']


def test_goal_checks_can_fail():
    base = {'sem': 0.0, 'min_contact': 1.0}
    res = {'table': {'III': {'all': dict(base, mean=2.0, worst=3.0)},
                     'III-paper': {'all': dict(base, mean=1.0, worst=1.5)},
                     'IV': {'all': dict(base, mean=1.6, worst=2.0, min_contact=0.9)}}, 'repeat': None}
    holds = [g['holds'] for g in goal_checks(res)]
    assert holds == [False, False, False, False]


def test_surfaces_spread_over_the_period():
    s = evaluation_surfaces()
    assert [x.family for x in s].count('wavy') == 8
    assert {x.family for x in s} == {'wavy', 'finer', 'coarser'}
    wavy = [x for x in s if x.family == 'wavy']
    assert len({round(x.angle, 6) for x in wavy}) == 8
    assert len({tuple(np.round(x.phase, 6)) for x in wavy}) == 8
