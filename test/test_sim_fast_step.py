"""The torque arm sim's lean step (``TorqueArmSim(fast=True)``, the default; used for the plain
friction plant with stiction and no clamp, the 1 kHz loop's case) against the plain reference
``step`` (``fast=False``): the same trajectory to 1e-12 over random torque sequences that make
joints stick, break away, slide and stick again."""

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vsa_cubebot_control.arm_setup import load_arm
from vsa_cubebot_control.servo import kernel as kernel_module
from vsa_cubebot_control.sim import torque_arm
from vsa_cubebot_control.sim.torque_arm import TorqueArmSim

SETUP = load_arm('k1607', armature=True)
#: the lean step's C arithmetic (sim/_torque_arm_kernel.c) wherever it is built, and its Python twin
KERNELS = [pytest.param('compiled', marks=pytest.mark.skipif(torque_arm._torque_arm_kernel is None,
                                                             reason='compiled sim step not built')), 'python']


@pytest.mark.parametrize('kernel', KERNELS)
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1))
def test_fast_step_equals_reference(kernel, seed):
    rng = np.random.default_rng(seed)
    robot, plant = SETUP.robot, SETUP.friction
    q0 = SETUP.configurations['figure3'] + rng.uniform(-0.3, 0.3, 7)
    v0 = rng.uniform(-0.05, 0.05, 7) * (rng.random(7) < 0.5)
    offset = rng.uniform(-2, 2, 7)
    sims = [TorqueArmSim(robot, 0.001, q0=q0, qdot0=v0, friction=plant, torque_offset=offset, fast=f, kernel=kernel)
            for f in (True, False)]
    assert sims[0].compiled == (kernel == 'compiled') and not sims[1].compiled
    g = pin.computeGeneralizedGravity(robot.model, robot.new_data(), q0)
    amp = rng.uniform(0, 3, 7) * plant.stiction          # below and above the breakaway levels
    flips = 0
    for k in range(200):
        tau = g + amp * np.sin(2 * np.pi * rng.uniform(0.5, 5) * k * 0.001 + rng.uniform(0, 6, 7))
        before = sims[1]._stuck.copy()
        for sim in sims:
            sim.step(tau)
        flips += int(np.count_nonzero(before != sims[1]._stuck))
        fast, ref = sims
        assert np.array_equal(fast._stuck, ref._stuck)
        assert np.array_equal(fast._slide_dir, ref._slide_dir)
        for name in ('q', 'qdot', 'friction_torque', 'effort'):
            a, b = getattr(fast, name), getattr(ref, name)
            assert np.abs(a - b).max() <= 1e-12 * max(np.abs(b).max(), 1.0), (k, name)
    assert sims[0].fast and not sims[1].fast


def test_fast_step_covers_stick_and_slip():
    """The sequence above does exercise both regimes (else the comparison proves little)."""
    robot, plant = SETUP.robot, SETUP.friction
    q0 = SETUP.configurations['figure3']
    sim = TorqueArmSim(robot, 0.001, q0=q0, friction=plant)
    g = pin.computeGeneralizedGravity(robot.model, robot.new_data(), q0)
    seen = set()
    for k in range(400):
        sim.step(g + 2.0 * plant.stiction * np.sin(2 * np.pi * 3 * k * 0.001))
        seen.add(tuple(sim._stuck))
    assert len(seen) > 2


@pytest.mark.parametrize('bad', [np.full(7, np.nan), np.zeros(6), np.r_[np.zeros(6), np.inf]])
def test_fast_step_rejects_bad_torque(bad):
    sim = TorqueArmSim(SETUP.robot, 0.001, q0=SETUP.configurations['figure3'], friction=SETUP.friction)
    with pytest.raises(Exception, match='tau'):
        sim.step(bad)


def test_compiled_step_is_built_and_selectable(monkeypatch):
    """make setup / colcon build it; VSA_CUBEBOT_KERNEL=python (or kernel='python') selects the Python step."""
    if torque_arm.KERNEL_IMPORT_ERROR and kernel_module.requested() == 'python':
        pytest.skip(f'{kernel_module.ENV_VAR}=python and the sim kernel not built: the pure-Python step is asked for')
    assert torque_arm._torque_arm_kernel is not None, torque_arm.KERNEL_IMPORT_ERROR
    monkeypatch.delenv(kernel_module.ENV_VAR, raising=False)   # the default first; the variable is set below
    robot, plant = SETUP.robot, SETUP.friction
    assert TorqueArmSim(robot, 0.001, friction=plant).compiled
    assert not TorqueArmSim(robot, 0.001, friction=plant, kernel='python').compiled
    monkeypatch.setenv('VSA_CUBEBOT_KERNEL', 'python')
    assert not TorqueArmSim(robot, 0.001, friction=plant).compiled
    monkeypatch.delenv('VSA_CUBEBOT_KERNEL')
    monkeypatch.setattr(torque_arm, '_torque_arm_kernel', None)        # not built: the Python step, cleanly
    sim = TorqueArmSim(robot, 0.001, q0=SETUP.configurations['figure3'], friction=plant)
    assert not sim.compiled
    sim.step(np.zeros(7))
    assert np.all(np.isfinite(sim.q))
