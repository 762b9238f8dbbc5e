"""The VSA-CubeBot arm with pen and surface (sim/vsa_arm.py), on the shipped configuration."""

from dataclasses import replace

import numpy as np
import pytest

from vsa_cubebot_control.arm.gravity import LinkInertia, gravity_torque
from vsa_cubebot_control.config_files import load_parameters, share_file
from vsa_cubebot_control.errors import ConfigError, InputError
from vsa_cubebot_control.experiments.circle_design import design_circle
from vsa_cubebot_control.design_setup import load_design_config
from vsa_cubebot_control.sim.surface import WavySurface
from vsa_cubebot_control.sim.vsa_arm import PlaneFrame, VsaArmSim
from vsa_cubebot_control.sim.world import (CONFIG_FILE, NODE_NAME, build_sim, make_surface,
                                           world_config_from_parameters)
from vsa_cubebot_control.vsa.elastic import PARAMS_A
from vsa_cubebot_control.vsa.gravity_compensation import gravity_compensated_equilibrium

A, K_SPRING = 6.7328, 0.0222   # spring parameter set A (the configured default)
K = K_SPRING
P_SOFT = np.arccosh(3.35 / (2 * A * K)) / A      # preset of the minimum usable stiffness
P_STIFF = np.arccosh(11.59 / (2 * A * K)) / A    # preset of the maximum


@pytest.fixture(scope='module')
def world():
    path = share_file(CONFIG_FILE)
    return world_config_from_parameters(load_parameters(path, NODE_NAME), str(path), path.parent)


@pytest.fixture(scope='module')
def plan():
    cfg = load_design_config()
    return cfg, design_circle(cfg)


def _sim(world, plan, surface=None, **changes):
    cfg, _ = plan
    w = replace(world, sim=replace(world.sim, **changes)) if changes else world
    return VsaArmSim(cfg.chain, cfg.links, [PARAMS_A] * 4, surface, PlaneFrame.from_circle(cfg.task), w.sim)


def test_config_defaults_are_the_papers(world):
    assert world.sim.pen_radius == pytest.approx(0.006)
    assert world.surface.waviness_height == pytest.approx(0.0117)
    assert world.surface.waviness_spacing == pytest.approx(0.0286)
    assert world.gravity_compensation is True
    # default reference: below the troughs (the compliant arm must touch there)
    assert world.reference_height < -world.surface.waviness_height / 2


def test_config_errors_name_the_key(world, tmp_path):
    path = share_file(CONFIG_FILE)
    params = load_parameters(path, NODE_NAME)
    bad = dict(params, **{'contact.friction_coefficient': -0.1})
    with pytest.raises(ConfigError, match='friction_coefficient'):
        world_config_from_parameters(bad, 'x.yaml')
    bad = dict(params, **{'surface.type': 'file', 'surface.file': ''})
    with pytest.raises(ConfigError, match='surface.file'):
        world_config_from_parameters(bad, 'x.yaml')
    grid = tmp_path / 'flat.npz'
    np.savez(grid, x=np.linspace(-0.1, 0.1, 5), y=np.linspace(-0.1, 0.1, 5), z=np.zeros((5, 5)))
    ok = dict(params, **{'surface.type': 'file', 'surface.file': 'flat.npz'})
    w = world_config_from_parameters(ok, 'x.yaml', tmp_path)
    surf = make_surface(w.surface, -0.004)
    assert surf.evaluate(0.0, 0.0)[0] == pytest.approx(0.004)


def test_unloaded_arm_rests_at_its_equilibrium(world, plan):
    _, design = plan
    sim = _sim(world, plan, gravity=(0.0, 0.0, 0.0))
    s = sim.reset(design.q[0], np.full(4, 0.5))
    assert s.q == pytest.approx(design.q[0], abs=1e-9)
    assert s.pen_tip == pytest.approx(design.positions[0], abs=1e-9)
    assert not s.in_contact and s.normal_force == 0.0


def test_free_compliant_arm_sags_as_the_elastic_model_predicts(world, plan):
    cfg, design = plan
    light = LinkInertia(cfg.links.masses * 0.05, cfg.links.coms)   # small deflection
    sim = VsaArmSim(cfg.chain, light, [PARAMS_A] * 4, None, PlaneFrame.from_circle(cfg.task), world.sim)
    q0 = design.q[0]
    preset = np.full(4, P_SOFT)
    s = sim.reset(q0, preset)
    g = gravity_torque(cfg.chain, light, q0, world.sim.gravity)          # numpy chain, not Pinocchio
    sigma = 2 * A * K * np.cosh(A * preset)                          # = 3.35 Nm/rad
    assert sigma == pytest.approx(np.full(4, 3.35))
    h = 1e-6
    G = np.column_stack([(gravity_torque(cfg.chain, light, q0 + h * e, world.sim.gravity)
                          - gravity_torque(cfg.chain, light, q0 - h * e, world.sim.gravity)) / (2 * h) for e in np.eye(4)])
    expected = -np.linalg.solve(np.diag(sigma) + G, g)               # first order in the load
    assert np.max(np.abs(expected)) > 5e-3                           # a visible sag
    assert s.q - q0 == pytest.approx(expected, rel=0.03, abs=2e-5)
    # the crude estimate -g / sigma is within 15 % on the loaded joints too
    loaded = np.abs(g) > 1e-3
    assert (s.q - q0)[loaded] == pytest.approx((-g / sigma)[loaded], rel=0.15)


def test_gravity_compensation_removes_the_sag(world, plan):
    cfg, design = plan
    sim = _sim(world, plan)
    q0 = design.q[0]
    for preset in (np.full(4, P_SOFT), np.full(4, P_STIFF)):
        s = sim.reset(q0, preset)
        sag = np.linalg.norm(s.pen_tip - design.positions[0])
        assert sag > 0.02                                            # centimetres at the pen
        g = gravity_torque(cfg.chain, cfg.links, q0, world.sim.gravity)
        eq = gravity_compensated_equilibrium(PARAMS_A, q0, preset, g)
        s = sim.reset(eq, preset)
        assert np.linalg.norm(s.pen_tip - design.positions[0]) < 1e-6


def _run(sim, design, eq, preset, seconds):
    sim.reset(eq[0], preset[0], q_guess=design.q[0])
    N = eq.shape[0]
    steps = int(seconds / sim.dt)
    states = []
    for k in range(steps):
        x = (k + 1) * sim.dt / 10.0 * N
        i = int(x) % N
        w = x - int(x)
        sim.set_references(eq[i] * (1 - w) + eq[(i + 1) % N] * w, preset[i] * (1 - w) + preset[(i + 1) % N] * w)
        states.append(sim.step())
    return states


def _references(world, plan, stiff):
    cfg, design = plan
    preset = np.tile(np.where(stiff, P_STIFF, P_SOFT), (design.q.shape[0], 1))
    g = gravity_torque(cfg.chain, cfg.links, design.q, world.sim.gravity)
    return gravity_compensated_equilibrium(PARAMS_A, design.q, preset, g), preset


def _min_distance_to_surface(surface, plane, c, r, n=161):
    """Distance from a sphere centre to densely sampled surface points (independent check)."""
    local = plane.to_plane(c)
    g = np.linspace(-1.5 * r, 1.5 * r, n)
    X, Y = np.meshgrid(local[0] + g, local[1] + g)
    Z = surface.height(X, Y)
    d2 = (X - local[0]) ** 2 + (Y - local[1]) ** 2 + (Z - local[2]) ** 2
    return float(np.sqrt(d2.min()))


@pytest.mark.parametrize('stiff', [(True, True, True, True), (False, False, False, False)])
def test_contact_never_penetrates(world, plan, stiff):
    _, design = plan
    surface = make_surface(world.surface, -0.012)    # low reference: pressing hard on the peaks
    sim = _sim(world, plan, surface)
    eq, preset = _references(world, plan, np.array(stiff))
    states = _run(sim, design, eq, preset, 3.0)
    clearance = np.array([s.clearance for s in states])
    assert clearance.min() >= 0.0
    assert np.mean([s.in_contact for s in states]) > 0.9
    r = world.sim.pen_radius
    for s in states[::15]:
        dist = _min_distance_to_surface(surface, sim.plane, s.sphere_centre, r)
        assert dist >= r - 2e-6           # sampling resolution of the check


def test_contact_wrench_balances_the_joint_torques(world, plan):
    _, design = plan
    surface = make_surface(world.surface, world.reference_height)
    sim = _sim(world, plan, surface)
    eq, preset = _references(world, plan, np.array([False, True, False, True]))
    states = _run(sim, design, eq, preset, 1.0)
    checked = 0
    mu = world.sim.friction
    for prev, s in zip(states[19::20], states[20::20]):
        if not (s.in_contact and s.converged):
            continue
        c, J6 = sim._sphere_centre6(s.q)
        lhs = s.shaft_torque + sim.gravity_torque(s.q)           # spring torque + gravity
        rhs = J6[:3].T @ s.contact_force + J6[3:].T @ s.contact_torque
        assert lhs == pytest.approx(rhs, abs=2e-4)
        # the force is the normal force plus at most mu N of friction (N of the previous step: lagged)
        normal_part = s.contact_force @ (s.sphere_centre - s.contact_point) / world.sim.pen_radius
        # friction lies in the previous step's tangent plane: up to ~0.1 rad off where the wavy surface curves sharply
        assert normal_part == pytest.approx(s.normal_force, abs=0.2 * mu * prev.normal_force)
        tangential = np.sqrt(max(s.contact_force @ s.contact_force - normal_part ** 2, 0.0))
        assert tangential <= mu * prev.normal_force * 1.001
        checked += 1
    assert checked >= 3


def test_coulomb_friction_opposes_sliding_on_a_flat_surface(world, plan):
    _, design = plan
    flat = WavySurface(height=0.0, offset=0.004)     # 4 mm above the drawing plane: pressing
    sim = _sim(world, plan, flat)
    eq, preset = _references(world, plan, np.array([False, True, False, True]))
    states = _run(sim, design, eq, preset, 2.0)
    n = sim.plane.normal
    mu = world.sim.friction
    sliding = 0
    for a, b in zip(states[100:-1], states[101:]):
        v = (b.sphere_centre - a.sphere_centre) / sim.dt
        v_t = v - (v @ n) * n
        if np.linalg.norm(v_t) < 5e-3 or not b.in_contact:
            continue
        f_t = b.contact_force - (b.contact_force @ n) * n
        # magnitude mu N (previous step's N: lagged), direction against the sliding velocity
        assert np.linalg.norm(f_t) == pytest.approx(mu * a.normal_force, rel=0.02)
        assert f_t @ v_t / (np.linalg.norm(f_t) * np.linalg.norm(v_t)) < -0.99
        sliding += 1
    assert sliding > 100


def test_module_that_stops_answering_holds_its_motors(world, plan):
    _, design = plan
    sim = _sim(world, plan)
    sim.reset(design.q[0], np.full(4, 0.5))
    sim.set_module_responding(2, False)
    before = sim.servo.theta[2].copy()
    for _ in range(50):
        sim.set_references(design.q[0] + 0.1, np.full(4, 0.5))
        s = sim.step()
    assert s.theta[2] == pytest.approx(before)
    assert abs(s.theta[0, 0] - (design.q[0, 0] + 0.1 + 0.5)) < 0.01
    assert not sim.module_responding[2]
    with pytest.raises(InputError):
        sim.set_module_responding(7, False)
    with pytest.raises(InputError):
        sim.set_references(np.zeros(3), np.zeros(4))


def test_state_has_what_the_node_publishes(world, plan):
    _, design = plan
    sim = build_sim(world, plan[0].chain, plan[0].links, [PARAMS_A] * 4, PlaneFrame.from_circle(plan[0].task))
    s = sim.reset(design.q[0], np.full(4, 0.5))
    s = sim.step()
    assert s.q.shape == (4,) and s.dq.shape == (4,) and s.theta.shape == (4, 2) and s.dtheta.shape == (4, 2)
    assert s.shaft_torque.shape == (4,)
    assert s.pen_tip.shape == (3,) and s.contact_force.shape == (3,) and s.contact_torque.shape == (3,)
    assert isinstance(s.in_contact, bool)
    assert s.time == pytest.approx(sim.dt)
    assert sim.deflection_exceeded.shape == (4,)


def test_joint_state_arrays_follow_the_topic_contract(world, plan):
    from vsa_cubebot_control.sim.vsa_arm import joint_state_arrays
    _, design = plan
    sim = _sim(world, plan)
    sim.reset(design.q[0], np.full(4, 0.5))
    s = sim.step()
    names, pos, vel, eff = joint_state_arrays(s)
    assert names[:3] == ['cube1_motor_1_joint', 'cube1_motor_2_joint', 'cube1_shaft_joint']
    assert len(names) == 12 and pos.shape == vel.shape == eff.shape == (12,)
    assert pos[2] == s.q[0] and pos[0] == s.theta[0, 0] and eff[5] == s.shaft_torque[1] and eff[3] == 0.0
    names, pos, _, _ = joint_state_arrays(s, responding=np.array([True, False, True, True]))
    assert len(names) == 9 and not any(n.startswith('cube2_') for n in names)


def test_a_height_map_file_draws_like_the_analytic_surface(world, plan, tmp_path):
    from vsa_cubebot_control.sim.surface import load_height_map
    _, design = plan
    analytic = make_surface(world.surface, world.reference_height)
    x = np.arange(-0.08, 0.08 + 1e-9, 0.0005)
    y = np.arange(-0.08, 0.08 + 1e-9, 0.0005)
    z = WavySurface().height(x[None, :], y[:, None])
    np.savez(tmp_path / 'wavy.npz', x=x, y=y, z=z)
    grid = load_height_map(tmp_path / 'wavy.npz', offset=-world.reference_height)
    eq, preset = _references(world, plan, np.array([False, True, False, True]))
    a = _run(_sim(world, plan, analytic), design, eq, preset, 1.5)
    b = _run(_sim(world, plan, grid), design, eq, preset, 1.5)
    tips_a = np.array([s.pen_tip for s in a])
    tips_b = np.array([s.pen_tip for s in b])
    assert np.max(np.linalg.norm(tips_a - tips_b, axis=1)) < 2e-4
    assert min(s.clearance for s in b) >= 0.0
    assert np.mean([s.in_contact for s in b]) == pytest.approx(np.mean([s.in_contact for s in a]), abs=0.02)


def test_dynamics_oscillates_at_the_lowest_natural_frequency(world, plan):
    """Undamped, no gravity, no surface: a modal displacement oscillates at sqrt(eig(K, M))."""
    import pinocchio as pin
    from scipy.linalg import eigh
    _, design = plan
    sim = _sim(world, plan, gravity=(0.0, 0.0, 0.0), dynamics=True, joint_damping=0.0, rate_hz=2000.0)
    q0 = design.q[0]
    preset = np.full(4, P_SOFT)
    sim.reset(q0, preset)
    K = np.diag(2 * A * K_SPRING * np.cosh(A * preset))           # springs at equilibrium
    M = pin.crba(sim.model, sim.data, q0)
    M = np.triu(M) + np.triu(M, 1).T
    w2, modes = eigh(K, M)
    omega, phi = np.sqrt(w2[0]), modes[:, 0]
    sim.set_state(q0 + 0.002 * phi / np.max(np.abs(phi)))
    proj = []
    for _ in range(int(3.5 * 2 * np.pi / omega / sim.dt)):
        s = sim.step()
        proj.append((s.q - q0) @ M @ phi)
    proj = np.array(proj)
    crossings = np.flatnonzero(np.sign(proj[1:]) != np.sign(proj[:-1]))
    assert len(crossings) >= 5
    period = 2 * np.mean(np.diff(crossings)) * sim.dt
    assert period == pytest.approx(2 * np.pi / omega, rel=0.02)
    # implicit Euler dissipates a little but keeps most of the amplitude over 3 periods at 2 kHz
    assert np.max(np.abs(proj[-len(proj) // 4:])) > 0.7 * np.max(np.abs(proj[:len(proj) // 4]))


def test_dynamics_overshoots_then_settles_where_the_quasi_static_arm_rests(world, plan):
    _, design = plan
    q0 = design.q[0]
    preset = np.full(4, P_SOFT)
    dyn = _sim(world, plan, dynamics=True, joint_damping=0.02)
    qs = _sim(world, plan)
    dyn.reset(q0, preset)
    qs.reset(q0, preset)
    target = q0 + np.array([0.05, 0.0, 0.0, 0.0])
    dyn.set_references(target, preset)
    qs.set_references(target, preset)
    traj = []
    for _ in range(int(4.0 / dyn.dt)):
        traj.append(dyn.step().q[0])
        final = qs.step().q
    traj = np.array(traj)
    assert dyn.state.q == pytest.approx(final, abs=2e-4)             # settled to the static rest
    assert np.max(traj) > final[0] + 0.005                           # it overshot on the way
