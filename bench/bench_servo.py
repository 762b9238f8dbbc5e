"""Servo cycle time per law on the 7-DOF models, against the bare Pinocchio calls each law needs.

Run: ``PYTHONPATH=. /work/venv/bin/python bench/bench_servo.py [--cycles N]``. For every law the
full ``CartesianStiffnessServo.step`` (guards, error, law, limits) is timed per cycle (median and
p99), next to the bare Pinocchio calls it needs (kinematics + Jacobian + gravity, plus inertia /
nonlinear terms for laws that use M), interleaved cycle by cycle in the same run, for the compiled
cycle (the default where the C kernel is built) and the pure-Python fast path. Goal (issue 13):
median <= 5x the bare kernels for every law (a ratio: it holds on any machine); the absolute goals of
issue 6 (median under 50 us for (6), 100 us for (11)) are printed for the record. ``--reference`` also
times the plain reference path (``fast=False``). The paper needed 50-60 ms for B alone.

Issue 15 rows (``+filt``, ``+ns``, ``+jl``, ``+all``): the same cycle with the command filter in
transition every cycle (target and stiffness, time constants 1 s so that neither arrives), the
null-space stiffness on, joint-limit avoidance with a margin that puts one joint inside it, or all
three, with the URDF effort cap on in every feature row. They run in the compiled cycle like the
plain rows. The null-space term needs M: its bare kernels add ``crba`` (M, what the compiled cycle
calls) for laws that do not already call ``computeAllTerms``; the Cholesky solves on M and J M^-1 J^T
are the servo's own work (inside the measured cycle, not in the bare reference). Law (2) with a target
in transition solves the IK of a new target every cycle, in the compiled cycle too: from the last
q_d (one or two iterations), the loop in C with one Pinocchio computeJointJacobians per iteration
(inside the measured cycle, not in bare). ``--no-features`` skips them.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from vsa_cubebot_control.arm_setup import load_arm  # noqa: E402
from vsa_cubebot_control.servo import kernel as kernel_module  # noqa: E402
from vsa_cubebot_control.servo.laws import LAWS  # noqa: E402
from vsa_cubebot_control.servo.servo import CartesianStiffnessServo  # noqa: E402

GOALS_US = {'jacobian_transpose': 50.0, 'dynamic_damping': 100.0}   # absolute goals of issue 6 (us)
GOAL_RATIO = 5.0     # issue 13: law cycle median / bare Pinocchio kernels, measured side by side
FEATURES = {'filt': ('filters',), 'ns': ('null_space',), 'jl': ('joint_limits',),
            'all': ('filters', 'null_space', 'joint_limits')}


def _trajectory(q0: np.ndarray, n: int) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n)[:, None]
    return q0 + 0.05 * np.sin(t * np.arange(1, 8)[None, :])


def _time_pair(fn_a, fn_b, qs, vs):
    """Per-cycle times (us) of two functions, interleaved cycle by cycle (a, b, a, b, ...), so both
    see the same machine: the ratio holds on a loaded machine, the absolute times do not."""
    a, b = np.empty(len(qs)), np.empty(len(qs))
    clock = time.perf_counter_ns
    for i in range(len(qs)):
        t0 = clock()
        fn_a(qs[i], vs[i], i)
        t1 = clock()
        fn_b(qs[i], vs[i], i)
        t2 = clock()
        a[i], b[i] = t1 - t0, t2 - t1
    return a / 1000.0, b / 1000.0


def bare_calls(robot, inertia: bool, mass_matrix: bool = False):
    """The Pinocchio kernels a law needs, called bare: FK + Jacobians + tip frame + gravity
    (laws without M), plus crba (M) with ``mass_matrix`` (the null-space stiffness), or
    computeAllTerms (M, nle) for laws with M."""
    model, data, tip = robot.model, robot.new_data(), robot.tip_frame_id

    def light(q, v, i):
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacement(model, data, tip)
        pin.getFrameJacobian(model, data, tip, pin.LOCAL_WORLD_ALIGNED)
        pin.computeGeneralizedGravity(model, data, q)

    def light_m(q, v, i):
        pin.computeJointJacobians(model, data, q)
        pin.crba(model, data, q)
        pin.updateFramePlacement(model, data, tip)
        pin.getFrameJacobian(model, data, tip, pin.LOCAL_WORLD_ALIGNED)
        pin.computeGeneralizedGravity(model, data, q)

    def heavy(q, v, i):
        pin.computeAllTerms(model, data, q, v)
        pin.updateFramePlacement(model, data, tip)
        pin.getFrameJacobian(model, data, tip, pin.LOCAL_WORLD_ALIGNED)
        pin.computeGeneralizedGravity(model, data, q)
    return heavy if inertia else light_m if mass_matrix else light


def enable(servo, setup, features, q0) -> None:
    """Turn on the issue-15 features of one bench row (see the module docstring)."""
    if 'filters' in features:
        servo.set_target_filter(time_constant=1.0, velocity_limit=0.5, angular_velocity_limit=1.0)
        servo.set_stiffness_filter(time_constant=1.0, rate_limit=1e5, rotational_rate_limit=1e4)
    if 'null_space' in features:
        servo.set_null_space(stiffness=50.0, damping=5.0, rest=q0)
    if 'joint_limits' in features:
        robot = setup.robot
        gap = np.minimum(q0 - robot.lower, robot.upper - q0)
        servo.set_joint_limit_avoidance(margin=float(gap.min()) + 0.1, stiffness=100.0, damping=5.0)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cycles', type=int, default=3000)
    parser.add_argument('--reference', action='store_true', help='time the plain reference path (fast=False) too')
    parser.add_argument('--no-features', action='store_true', help='skip the issue-15 rows (filters, null space, '
                        'joint limits)')
    parser.add_argument('--no-python', action='store_true', help='skip the pure-Python fast path (kernel=python)')
    args = parser.parse_args(argv)
    default = CartesianStiffnessServo(load_arm('k1607').robot).kernel      # what a node runs here
    paths = [default] + ([] if args.no_python or default == 'python' else ['python']) + \
        (['reference'] if args.reference else [])
    if default != 'compiled':
        print(f'(the compiled kernel is not used here: {kernel_module.IMPORT_ERROR or kernel_module.ENV_VAR + " says python"})')
    print(f'servo cycle time, {args.cycles} cycles per entry, times in microseconds (one run, shared machine); '
          f'each law interleaved cycle by cycle with the bare Pinocchio kernels it needs')
    print(f'{"arm":6} {"law":40} {"path":9} {"median":>7} {"p99":>7} {"bare med":>8} {"ratio":>6} '
          f'{"goal":>5} {"met":>4} {"abs goal":>8} {"med/abs":>7}')
    verdicts = []
    for arm_name in ('k1607', 'panda'):
        setup = load_arm(arm_name)
        q0 = setup.configurations['figure3']
        qs = _trajectory(q0, args.cycles)
        vs = np.gradient(qs, axis=0) * 100.0
        entries = [(name, cls, 1, '') for name, cls in LAWS.items()]
        entries += [('dynamic_damping', LAWS['dynamic_damping'], 7, '')]
        if not args.no_features:
            entries += [(name, LAWS[name], 1, f) for name in ('jacobian_transpose', 'dynamic_damping')
                        for f in ('filt', 'ns', 'jl')]
            entries += [(name, cls, 1, 'all') for name, cls in LAWS.items()]
        for name, cls, every, feat in entries:
            for path in paths:
                fast = path != 'reference'
                servo = CartesianStiffnessServo(setup.robot, algorithm=name, stiffness=[5000] * 3 + [500] * 3,
                                                joint_damping=setup.joint_damping, friction=setup.compensation,
                                                torque_limit=[1e5] * 7, fast=fast,
                                                kernel=path if fast else 'auto', effort_cap=bool(feat))
                if every > 1:
                    servo.set_damping_update_cycles(every)
                features = FEATURES.get(feat, ())
                enable(servo, setup, features, q0)
                servo.step(q0, np.zeros(7), -0.001)            # the filters start from this cycle
                servo.kin.update(q0)
                servo.set_target(servo.kin.p + [0.01, 0.0, 0.0], servo.kin.R)
                if 'filters' in features:
                    servo.set_stiffness([15000] * 3 + [1500] * 3)

                def cycle(q, v, i, servo=servo):
                    servo.step(q, v, i * 0.001)
                bare = bare_calls(setup.robot, cls.needs_inertia or cls.needs_nle, 'null_space' in features)
                _time_pair(bare, cycle, qs[:300], vs[:300])                      # warm-up
                tb, t = _time_pair(bare, cycle, qs, vs)
                med, p99, ref = float(np.median(t)), float(np.percentile(t, 99)), float(np.median(tb))
                ratio = med / ref
                goal = GOALS_US.get(name) if every == 1 else None
                label = (name + ' (' + cls.equation + ')' + (f' B/{every}' if every > 1 else '')
                         + (f' +{feat}' if feat else ''))
                met = 'yes' if ratio <= GOAL_RATIO else 'NO'
                if path == default:
                    verdicts.append(f'{arm_name} {label}: {ratio:.2f} (goal <= {GOAL_RATIO:.0f}) {met}')
                shown = servo.kernel if fast else path
                if servo._compiled is not None and servo._compiled.cycles < len(qs) // 2:
                    shown = 'python*'                      # compiled servo, cycles on the Python path
                print(f'{arm_name:6} {label:40} {shown:9} {med:7.1f} {p99:7.1f} {ref:8.1f} '
                      f'{ratio:6.2f} {"<=" + format(GOAL_RATIO, ".0f"):>5} {met if path == default else "":>4} '
                      f'{format(goal, ".0f") if goal else "-":>8} {format(med / goal, ".2f") if goal else "-":>7}',
                      flush=True)
    print('bare: computeJointJacobians + updateFramePlacement + getFrameJacobian + computeGeneralizedGravity '
          '(laws without M); the same with computeAllTerms for computeJointJacobians (laws with M)')
    print('B/7: B of (11) recomputed every 7th cycle (~53 ms at 133 Hz, the paper\'s update interval)')
    print('+filt: target + stiffness filter in transition every cycle; +ns: null-space stiffness (bare + crba, '
          'or computeAllTerms for laws with M; the solves on M and J M^-1 J^T are in the cycle, not in bare); '
          '+jl: joint-limit avoidance, one joint inside the margin; +all: the three together; the URDF effort cap '
          'on in every + row')
    print('python*: the compiled servo ran most cycles on the Python path (none expected: law (2) in a target '
          'transition runs compiled, its IK from the last q_d each cycle, computeJointJacobians per iteration)')
    print('paper: B of (11) alone took 50-60 ms per update on the 1990 NIST testbed')
    print('paths: compiled = the C kernel (servo/kernel.py, the default where built), python = the pure-Python fast '
          'path (kernel=python), reference = fast=False (the test oracle)')
    print(f'acceptance (issue 13): law cycle median <= 5x the bare Pinocchio kernels, every law, both arms '
          f'({default} path, what the node runs):')
    for line in verdicts:
        print('  ' + line)
    return 0


if __name__ == '__main__':
    sys.exit(main())
