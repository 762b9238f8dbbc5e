"""Seed 001 sec. 5: static stiffness tests on the simulated arm with the tool clamped to a pedestal.

Procedure (paper): clamp the tool through the F/T sensor; for each of the 6 world directions
command a positive and a negative offset sized for about 75 N / 13 Nm; read the nominal wrench
before each offset and subtract it; rotate the sensor wrench into world axes; fit the 6x6
stiffness row by row by multiple linear regression against all 12 commanded offsets.
"""

import math
from dataclasses import dataclass, field
from typing import Callable, List, Optional, Sequence

import numpy as np

from ..servo.servo import CartesianStiffnessServo
from ..sim.torque_arm import ControlLoop, TorqueArmSim, physics_step_for
from ..arm_setup import ArmSetup
from ..metrics.stiffness_fit import fit_stiffness_matrix

FORCE = 75.0      # N, the paper's translational test force (ArmSetup.test_force)
MOMENT = 13.0     # Nm, the paper's test moment (ArmSetup.test_moment)


@dataclass
class StaticCase:
    """One static test: law, desired diagonal stiffness, configuration, friction on/off."""

    algorithm: str
    kt: float                   # N/m
    kr: float                   # Nm/rad
    configuration: str = 'figure3'
    friction: bool = True
    label: str = ''


@dataclass
class StaticResult:
    arm: str
    case: StaticCase
    desired: List[float]
    fitted: np.ndarray
    offsets: np.ndarray
    wrenches: np.ndarray
    expected: Optional[np.ndarray] = None     # e.g. Lambda Kp for operational space
    extra: dict = field(default_factory=dict)

    def ratio(self) -> np.ndarray:
        """Fitted diagonal over desired diagonal."""
        return np.diag(self.fitted) / np.array(self.desired)


def make_servo(setup: ArmSetup, algorithm: str, stiffness: Sequence[float], friction: bool,
               kz: Optional[float] = None) -> CartesianStiffnessServo:
    """A servo configured as in the paper for this arm (no torque-rate limit, wide error clamp)."""
    servo = CartesianStiffnessServo(setup.robot, algorithm=algorithm, stiffness=list(stiffness),
                                    joint_damping=setup.joint_damping,
                                    friction=setup.compensation if friction else None,
                                    max_translation_error=math.inf, max_rotation_error=math.inf,
                                    stale_timeout=math.inf)
    servo.set_self_motion(stiffness=setup.self_motion_stiffness, damping=setup.self_motion_damping)
    if servo.elbow is not None:
        servo.elbow.v_ref = setup.elbow_reference / np.linalg.norm(setup.elbow_reference)
    return servo


def run_static(setup: ArmSetup, case: StaticCase, settle: float = 0.45, hold: float = 0.06,
               progress: Optional[Callable[[str], None]] = None,
               configure: Optional[Callable[[CartesianStiffnessServo], None]] = None) -> StaticResult:
    """Run the 12-offset procedure for one case and fit the stiffness; ``configure(servo)`` may set
    more servo options first (e.g. null-space stiffness)."""
    period = setup.control_period
    q0 = setup.configurations[case.configuration]
    sim = TorqueArmSim(setup.robot, dt=physics_step_for(period), q0=q0,
                       friction=setup.friction if case.friction else None)
    sim.clamp_tool()
    p0, R0 = sim.clamp.p0.copy(), sim.clamp.R0.copy()
    desired = [case.kt] * 3 + [case.kr] * 3
    servo = make_servo(setup, case.algorithm, desired, case.friction)
    if configure is not None:
        configure(servo)
    servo.set_target(p0, R0)
    loop = ControlLoop(sim, servo.step, period)
    samples: List[np.ndarray] = []

    def record(t, q, v, tau):
        # F/T sensor reading (pedestal on tool, sensor axes) rotated into world axes with the sensor's
        # orientation, sign flipped: the force the arm exerts on the pedestal
        f = sim.sensor_wrench()
        samples.append(-np.concatenate([R0 @ f[:3], R0 @ f[3:]]))

    def measure() -> np.ndarray:
        samples.clear()
        loop.run(hold, record)
        return np.mean(samples, axis=0)

    loop.run(settle)
    expected = None
    if servo.algorithm == 'operational_space':
        servo.kin.update(sim.q, inertia=True)
        J = servo.kin.J
        lam = np.linalg.inv(J @ np.linalg.solve(servo.kin.M, J.T))
        expected = lam @ np.diag(desired)
    offsets, wrenches = [], []
    for axis in range(6):
        k_axis = expected[axis, axis] if expected is not None else desired[axis]
        size = (setup.test_force if axis < 3 else setup.test_moment) / k_axis
        for sign in (1.0, -1.0):
            nominal = measure()
            d = np.zeros(6)
            d[axis] = sign * size
            p, R = p0.copy(), R0.copy()
            if axis < 3:
                p[axis] += d[axis]
            else:
                w = d[3:]
                ang = np.linalg.norm(w)
                k = w / ang
                Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
                R = (np.eye(3) + math.sin(ang) * Kx + (1 - math.cos(ang)) * Kx @ Kx) @ R0
            servo.set_target(p, R)
            loop.run(settle)
            loaded = measure()
            offsets.append(d)
            wrenches.append(loaded - nominal)
            servo.set_target(p0, R0)
            loop.run(settle)
        if progress:
            progress(f'  axis {axis + 1}/6 done')
    X, Y = np.array(offsets), np.array(wrenches)
    return StaticResult(arm=setup.key, case=case, desired=desired, fitted=fit_stiffness_matrix(X, Y).matrix, offsets=X,
                        wrenches=Y, expected=expected)


def default_cases(full: bool = False) -> List[StaticCase]:
    """Table I (JT, 3 stiffness sets) and Table II (figure-4 configuration, (7), (11)) with friction;
    (6), (7), (9), (11) without friction; operational space (8) without friction in two configurations."""
    cases = [StaticCase('jacobian_transpose', kt, kr, 'figure3', True, f'Table I {kt:.0f}/{kr:.0f}')
             for kt, kr in ((500, 50), (5000, 500), (15000, 1500))]
    cases += [StaticCase('jacobian_transpose', 5000, 500, 'figure4', True, 'Table II figure-4 configuration'),
              StaticCase('augmented_jacobian_transpose', 5000, 500, 'figure3', True, 'Table II augmented (7)'),
              StaticCase('dynamic_damping', 5000, 500, 'figure3', True, 'Table II dynamic damping (11)')]
    cases += [StaticCase(a, 5000, 500, 'figure3', False, 'no friction')
              for a in ('jacobian_transpose', 'augmented_jacobian_transpose', 'cartesian_damping',
                        'dynamic_damping')]
    cases += [StaticCase('operational_space', 5000, 500, c, False, 'no friction: Lambda Kp')
              for c in ('figure3', 'third')]
    if full:
        cases += [StaticCase('jacobian_transpose', kt, kr, 'figure3', False, 'no friction')
                  for kt, kr in ((500, 50), (15000, 1500))]
        cases += [StaticCase('joint_stiffness', 5000, 500, 'figure3', False, 'no friction')]
    return cases
