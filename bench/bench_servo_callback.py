"""In-process cost of one joint-state callback: the servo node against the loop echo, thread CPU time.

    PYTHONPATH=. .venv/bin/python bench/bench_servo_callback.py [--blocks 20] [--calls 200] [--arm k1607]

Both nodes (``cartesian_stiffness_servo`` with its defaults, jacobian transpose; ``bench/loop_echo_node.py``)
are built in this process on the dds transport (random ROS_DOMAIN_ID, loopback); after the servo's
activation ramp each gets the same freshly encoded 7-joint JointState bytes, decoded as the
subscription decodes them, and its joint-state callback runs: decode, mapping, the servo cycle, the
command's encode and DDS write (no reader matched), the bookkeeping after it and every 10th cycle the
feedback topics; diagnostics are not in it (their timer does not run here). Measured is the thread CPU
time (``time.thread_time_ns``) per call, in blocks of ``--calls`` calls, the variants interleaved block
by block, so that a loaded machine slows all of them alike; printed are the block medians and
servo/echo. Also timed the same way: the decode alone, the compiled cycle (``CompiledCycle.step``),
its C call alone and its Pinocchio call. This resolves changes of ~1 us that the closed-loop bench
(bench_servo_loop.py, +-10 us per cycle between runs) cannot; it measures warm caches, the loop's
cycles cost ~3x these figures.
"""

import argparse
import os
import random
import sys
import time

import numpy as np
import pinocchio as pin

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)
sys.path.insert(0, os.path.join(REPO, 'bench'))
os.environ['ROS_DOMAIN_ID'] = str(random.SystemRandom().randint(100, 200))
os.environ['CYCLONEDDS_URI'] = 'file://' + os.path.join(REPO, 'config', 'cyclonedds_loopback.xml')

from vsa_cubebot_control.arm_setup import load_arm  # noqa: E402
from vsa_cubebot_control.nodes.cartesian_stiffness_servo import CartesianStiffnessServoNode  # noqa: E402
from vsa_cubebot_control.transport.fixed_cdr import decode_joint_state_arrays, encode_joint_state  # noqa: E402
from vsa_cubebot_control.transport.messages import Header, JointState, Time  # noqa: E402
from vsa_cubebot_control.transport.select import create_transport  # noqa: E402
import loop_echo_node  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--blocks', type=int, default=20, help='interleaved blocks per variant')
    parser.add_argument('--calls', type=int, default=200, help='calls per block')
    parser.add_argument('--arm', default='k1607')
    args = parser.parse_args()
    if args.blocks < 1 or args.calls < 1:
        parser.error('--blocks and --calls take counts >= 1')
    setup = load_arm(args.arm)
    q0 = setup.configurations['figure3']
    n = setup.robot.nv
    msg = JointState(header=Header(stamp=Time(sec=0, nanosec=0), frame_id=''), name=list(setup.robot.joint_names),
                     position=q0.tolist(), velocity=[1e-3] * n, effort=[0.0] * n)

    def fresh() -> bytes:
        """The joint state stamped now (the servo rejects old stamps), as the sim publishes it."""
        ns = time.time_ns()
        msg.header.stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        return encode_joint_state(msg)

    servo_tr = create_transport('cartesian_stiffness_servo', parameter_overrides=[f'arm:={args.arm}'])
    echo_tr = create_transport('loop_echo', parameter_overrides=[f'arm:={args.arm}'])
    try:
        node = CartesianStiffnessServoNode(servo_tr)
        echo = loop_echo_node.LoopEchoNode(echo_tr)
        servo_cb = next(s for s in servo_tr._subs if s.topic == '/joint_states').callback
        echo_cb = next(s for s in echo_tr._subs if s.topic == '/joint_states').callback
        print(f'warming up (activation and its {node.servo.activation_ramp_s:g} s stiffness ramp) ...', flush=True)
        end = time.monotonic() + 5.0
        while time.monotonic() < end and (node.servo.status.mode != 'servo' or node.servo._ramp is not None):
            servo_cb(decode_joint_state_arrays(fresh()))
            servo_tr.spin_once(0.0)           # the lifecycle's activation
            time.sleep(0.0005)
        if node.servo.status.mode != 'servo' or node.servo._ramp is not None:
            print(f'the servo did not reach its ordinary cycle: mode {node.servo.status.mode}', file=sys.stderr)
            return 1
        servo, compiled = node.servo, node.servo._compiled
        state = decode_joint_state_arrays(fresh())
        q, qdot = node.mapper.map(state.name, state.position, state.velocity)
        captured = {}
        if compiled is not None:
            kernel = compiled._k

            class Capture:                    # one cycle's C-call arguments, to time the C call alone
                def cycle(self, *a):
                    captured['args'] = list(a)
                    return kernel.cycle(*a)

                def limit(self, *a):
                    return kernel.limit(*a)
            compiled._k = Capture()
            now = servo_tr.now()
            getattr(compiled, '_step_general', compiled.step)(q, qdot, now, now, now)   # (the Python glue: the C call)
            compiled._k = kernel

        def compiled_step(_data):
            now = servo_tr.now()
            return compiled.step(q, qdot, now, now, now)

        def c_call(_data):
            c_args = captured['args']
            c_args[3] = servo_tr.now()
            return kernel.cycle(*c_args)

        model, data = servo.robot.model, servo.kin.data
        variants = {
            'decode only': decode_joint_state_arrays,
            'echo callback (decode included)': lambda b: echo_cb(decode_joint_state_arrays(b)),
            'servo callback (decode included)': lambda b: servo_cb(decode_joint_state_arrays(b)),
        }
        if compiled is not None and 'args' in captured:
            variants.update({'servo: CompiledCycle.step': compiled_step, 'servo: its C call': c_call,
                             'servo: its Pinocchio call': lambda _b: pin.computeJointJacobians(model, data, q)})
        blocks = {name: [] for name in variants}
        clock = time.thread_time_ns
        for b in range(args.blocks):
            for name, fn in variants.items():
                total = 0
                for _ in range(args.calls):
                    sample = fresh()
                    c0 = clock()
                    fn(sample)
                    total += clock() - c0
                blocks[name].append(total / args.calls * 1e-3)
            print(f'\rblock {b + 1}/{args.blocks}', end='', flush=True)
        print()
        if servo.status.mode != 'servo':
            print(f'the servo left its ordinary cycle during the run: {servo.status.reason}', file=sys.stderr)
            return 1
        print(f'joint-state callback, thread CPU time per call (us), {args.arm}, servo kernel {servo.kernel}; '
              f'{args.blocks} interleaved blocks x {args.calls} calls per variant')
        print(f'{"variant":36s} {"median":>8s} {"p25":>8s} {"p75":>8s}')
        med = {}
        for name, values in blocks.items():
            med[name] = float(np.median(values))
            print(f'{name:36s} {med[name]:8.2f} {np.percentile(values, 25):8.2f} {np.percentile(values, 75):8.2f}')
        s, e, d = (med['servo callback (decode included)'], med['echo callback (decode included)'],
                   med['decode only'])
        print(f'servo/echo callback: {s / e:.2f}; servo - echo: {s - e:.2f} us; without the shared decode: '
              f'{(s - d) / (e - d):.2f}x (load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)')
        return 0
    finally:
        servo_tr.shutdown()
        echo_tr.shutdown()


if __name__ == '__main__':
    sys.exit(main())
