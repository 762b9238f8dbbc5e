"""The ``cartesian_stiffness_servo`` node with a per-cycle cost breakdown (for ``bench_servo_loop.py --breakdown``).

Runs the real node on the real transport; timers are wrapped around the methods one cycle goes
through, and each cycle's time is split into exclusive stage times (a nested call's time is
taken out of its caller's)::

    python bench/servo_profile_node.py --profile-file F.npz --transport dds [--ros-args ...]

(with ``VSA_CUBEBOT_PROFILE_TREE=DIR``: the servo node of the checkout in DIR, same timers)

Stages: receive+deserialise (the joint-state subscription's take + decode, up to the callback),
joint-name mapping, kinematics+dynamics (Pinocchio and the tool/elbow quantities), law (pose
error, the law's torque and the servo's glue around it: frames, elbow target, blending; with the
compiled cycle of servo/kernel.py: its one C call, which also applies the limits),
limits+checks (the rest of ``servo.step``: input guards, error clamp, rate and torque limits), serialise (command message + CDR), write (the DDS write call), other
(callback glue, counters, feedback topics, diagnostics). One cycle = one dispatch of the joint-state
subscription that ran the callback. At shutdown the per-cycle stage times (ns) go to ``F.npz``.
Each timer costs ~0.3-1 us itself; the bench reports that overhead next to the breakdown.
"""

import gc
import os
import sys
import time

import numpy as np

#: the checkout whose servo node is profiled (bench_servo_loop --breakdown --baseline DIR sets it to DIR);
#: default this one. An older checkout may lack the compiled kernel: optional here
TREE_ENV_VAR = 'VSA_CUBEBOT_PROFILE_TREE'
_HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.environ.get(TREE_ENV_VAR) or _HERE)


def _this_trees_output_files():
    """This checkout's output_files (atomic_output), whichever tree's package is imported (it imports
    nothing of the package; an older checkout may not have it)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location('_profile_output_files',
                                                  os.path.join(_HERE, 'vsa_cubebot_control', 'output_files.py'))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


from vsa_cubebot_control.nodes import cartesian_stiffness_servo as node_module  # noqa: E402
from vsa_cubebot_control.servo import servo as servo_module  # noqa: E402
from vsa_cubebot_control.transport import run_node  # noqa: E402
atomic_output = _this_trees_output_files().atomic_output
try:
    from vsa_cubebot_control.servo import kernel as kernel_module  # noqa: E402
except ImportError:                 # a checkout from before the compiled cycle
    kernel_module = None

STAGES = ('receive+deserialise', 'joint-name mapping', 'kinematics+dynamics', 'law', 'limits+checks',
          'serialise', 'write', 'other')
CAPACITY = 200_000


class StageProfiler:
    """Exclusive time per stage per cycle: a stack of open timers, children subtracted from parents."""

    def __init__(self) -> None:
        self.index = {s: i for i, s in enumerate(STAGES)}
        self.times = np.zeros((CAPACITY, len(STAGES)), dtype=np.int64)
        self.hooks = np.zeros(CAPACITY, dtype=np.int32)   # timers entered per cycle (overhead estimate)
        self.cycles = 0
        self._acc = [0] * len(STAGES)
        self._stack = []       # [stage index, start ns, child ns]
        self._entered = 0
        self.active = False    # inside a joint-state dispatch that ran the callback

    def wrap(self, obj, attr: str, stage: str, top: bool = False) -> bool:
        fn = getattr(obj, attr, None)
        if fn is None:
            return False
        k = self.index[stage]
        clock = time.perf_counter_ns
        stack, acc = self._stack, self._acc

        def timed(*args, **kwargs):
            if not stack and not top:
                return fn(*args, **kwargs)           # not inside a profiled cycle
            frame = [k, clock(), 0]
            stack.append(frame)
            try:
                return fn(*args, **kwargs)
            finally:
                dt = clock() - frame[1]
                stack.pop()
                acc[k] += dt - frame[2]
                self._entered += 1
                if stack:
                    stack[-1][2] += dt
                elif top:
                    self._end_cycle()
        setattr(obj, attr, timed)
        return True

    def mark_active(self) -> None:
        self.active = True

    def _end_cycle(self) -> None:
        if self.active and self.cycles < CAPACITY:
            self.times[self.cycles] = self._acc
            self.hooks[self.cycles] = self._entered
            self.cycles += 1
        self.active = False
        self._entered = 0
        for i in range(len(self._acc)):
            self._acc[i] = 0


class GcPauses:
    """Every garbage collection in the node (gc.callbacks): generation, duration (ns), inside a cycle or not."""

    def __init__(self, prof: 'StageProfiler') -> None:
        self.prof = prof
        self.gen = np.zeros(CAPACITY, dtype=np.int8)
        self.ns = np.zeros(CAPACITY, dtype=np.int64)
        self.in_cycle = np.zeros(CAPACITY, dtype=bool)
        self.count = 0
        self._start = 0
        gc.callbacks.append(self._callback)

    def _callback(self, phase: str, info: dict) -> None:
        if phase == 'start':
            self._start = time.perf_counter_ns()
        elif self.count < CAPACITY:
            self.gen[self.count] = info['generation']
            self.ns[self.count] = time.perf_counter_ns() - self._start
            self.in_cycle[self.count] = bool(self.prof._stack)
            self.count += 1


class _KernelTimers:
    """The compiled kernel's two methods as plain attributes (so that they can be wrapped)."""

    def __init__(self, kernel) -> None:
        self.cycle = kernel.cycle
        self.limit = kernel.limit


def profiled_node(path: str):
    """A node factory: the servo node with :class:`StageProfiler` timers on its cycle."""
    prof = StageProfiler()
    pauses = GcPauses(prof)

    def factory(transport):
        node = node_module.CartesianStiffnessServoNode(transport)
        sub = next(s for s in transport._subs if s.topic == '/joint_states')
        prof.wrap(sub, 'dispatch', 'receive+deserialise', top=True)
        callback = sub.callback

        def on_state(*args):
            prof.mark_active()
            return callback(*args)
        sub.callback = on_state
        prof.wrap(sub, 'callback', 'other')
        for attr in ('_cycle', '_command', '_after_command'):   # (an older checkout has only _cycle)
            prof.wrap(node, attr, 'other')
        prof.wrap(node.mapper, 'map', 'joint-name mapping')
        srv = node.servo
        prof.wrap(srv, 'step', 'limits+checks')
        prof.wrap(srv, '_servo', 'law')
        prof.wrap(srv, '_limit', 'limits+checks')
        prof.wrap(srv.limits, 'clamp_error', 'limits+checks')
        prof.wrap(srv.kin, 'update', 'kinematics+dynamics')
        if srv.elbow is not None:
            prof.wrap(srv.elbow, 'evaluate', 'kinematics+dynamics')
        prof.wrap(servo_module, 'pose_error', 'law')
        compiled = getattr(srv, '_compiled', None)
        if compiled is not None and kernel_module is not None:
            # the compiled cycle (servo/kernel.py): its Pinocchio calls are kinematics+dynamics, the C call
            # (pose error, law, compensation, limits) is law, the kernel's limit after a Python-path cycle
            # is limits+checks; the C object takes no attributes, so a Python stand-in holds the timers
            proxy = _KernelTimers(compiled._k)
            prof.wrap(proxy, 'cycle', 'law')
            prof.wrap(proxy, 'limit', 'limits+checks')
            compiled._k = proxy
            for fn in ('computeAllTerms', 'computeJointJacobians', 'computeGeneralizedGravity'):
                prof.wrap(kernel_module.pin, fn, 'kinematics+dynamics')
        for name in servo_module.LAWS:
            try:
                law = srv._get_law(name)
            except Exception:   # noqa: BLE001 - a law this arm does not have
                continue
            prof.wrap(law, 'torque', 'law')
        for attr in ('command_dimension', 'command_label'):
            prof.wrap(node_module, attr, 'serialise')
        pub = node.cmd_pub
        prof.wrap(pub, 'publish', 'serialise')
        prof.wrap(pub, 'publish_serialized', 'write')
        original_close = getattr(node, 'close', None)

        def close():
            if original_close is not None:
                original_close()
            def write(tmp):
                with open(tmp, 'wb') as fh:
                    np.savez(fh, times_ns=prof.times[:prof.cycles].copy(), hooks=prof.hooks[:prof.cycles].copy(),
                             stages=np.array(STAGES), hook_cost_ns=hook_cost_ns(),
                             gc_generation=pauses.gen[:pauses.count].copy(), gc_ns=pauses.ns[:pauses.count].copy(),
                             gc_in_cycle=pauses.in_cycle[:pauses.count].copy())
            atomic_output(os.path.abspath(path), write)
        node.close = close
        return node
    return factory


def hook_cost_ns() -> float:
    """Median cost (ns) of one timer around an empty call, measured here."""
    prof = StageProfiler()

    class Empty:
        def f(self):
            return None
    e = Empty()
    prof.wrap(e, 'f', 'other', top=True)
    clock = time.perf_counter_ns
    samples = []
    for _ in range(2000):
        t0 = clock()
        e.f()
        samples.append(clock() - t0)
    plain = Empty()
    base = []
    for _ in range(2000):
        t0 = clock()
        plain.f()
        base.append(clock() - t0)
    return float(np.median(samples) - np.median(base))


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if '--profile-file' not in argv:
        print('servo_profile_node: error: --profile-file F.npz is required', file=sys.stderr)
        return 2
    i = argv.index('--profile-file')
    path = argv[i + 1]
    del argv[i:i + 2]
    return run_node(profiled_node(path), argv, node_module.NODE_NAME)


if __name__ == '__main__':
    sys.exit(main())
