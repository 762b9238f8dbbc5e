"""Closed-loop benchmark: cartesian_stiffness_servo + torque_arm_sim, two processes, 1 kHz, dds and rclpy.

    PYTHONPATH=. /work/venv/bin/python bench/bench_servo_loop.py [--seconds 5] [--rounds 4]
        [--modes normal,rt,rt_pinned] [--transports dds,ros] [--algorithm jacobian_transpose]
        [--plot out/bench_servo_loop_latency.png]

``--transports``: both nodes of a loop on the embedded ``dds`` backend, or both on ``ros`` (rclpy
with rmw_cyclonedds_cpp; needs a sourced ROS 2, e.g. ``bash tools/with_ros2.sh python ...``);
default both where rclpy imports, else dds only. Each table then has the rclpy columns beside
the dds ones and their ratio, measured in the same run (interleaved).

The sim (physics and joint states at 1 kHz, wall-clock timer) stamps each joint state with its
publication time; the servo (trigger joint_state) answers each with an effort command whose
layout names that stamp. Command latency = arrival of the command at the sim - the joint
state's stamp (same machine clock). A missed cycle = no command computed from a joint state
(or from a newer one) reached the sim within 1 ms (one period) of that state's stamp: the
servo + two DDS hops missed the deadline. Also printed: stale steps = the sim published its
next state before the previous one was answered (the old definition; it also counts the sim's
own timer jitter), and the sim's late ticks (> 0.5 ms late: the machine's wake-up tail).

Side by side in one run: the same loop with ``bench/loop_echo_node.py`` in place of the servo
(answers at once with a constant command: the floor of this machine, the two DDS hops and the
Python message handling), each under normal scheduling and under ``rt`` = what a real-time
deployment of a 1 kHz loop sets (SCHED_FIFO 20, a /dev/cpu_dma_latency 0 request and mlockall,
through the nodes' VSA_CUBEBOT_RT_PRIORITY / _CPU_DMA_LATENCY_US / _LOCK_MEMORY; needs root or CAP_SYS_NICE,
else the table says NOT APPLIED). Runs are interleaved (echo, servo, echo2, then servo, echo2, echo:
each round starts one place further on, so no partner always runs first) so all see the same
machine; counts are summed over the rounds. ``rt_pinned`` adds one CPU per node
(VSA_CUBEBOT_CPU_AFFINITY: the sim on the first CPU, the servo or echo on the last). Goals (issue 6): p99 latency < 1 ms,
missed cycles < 0.1 %. Random ROS_DOMAIN_ID per run; the first second after the first command
is warm-up and not counted. Plot: complementary CDF of the latency per configuration.

Issue 13 goals (ratios measured side by side, so they hold on any machine): servo/echo missed
cycles <= 1.5, p99 latency <= 1.5, process CPU time per cycle <= 2 (all threads, /proc schedstat,
over the measured window, per joint state the sim published); the absolute goals above stay in the
table for the record. The acceptance ratios are of the pooled figures: missed = misses summed over
the rounds / cycles summed, p99 of all latency samples of a column pooled, CPU = the mean over the
rounds of each run's CPU per cycle; servo over the **echo floor** = both echo columns (echo and
echo2, the same program run twice in every round) pooled, since session 6 (before: the echo column
alone, which is still printed: one column of the same program came out 1.62x the other in 8 x 30 s).

How far those ratios can be trusted (printed below them, labelled, not the acceptance statistic):
``echo2`` is the same echo node again as a third interleaved column (default partners
echo,servo,echo2), so echo2/echo is the noise floor of a servo/echo ratio; for servo/echo and
echo2/echo the ratio per round (a round's runs are interleaved), their median, and a bootstrap 90 %
interval of the pooled ratio (rounds resampled with replacement, a round's runs kept together;
2000 resamples, 500 for p99). Misses come in stalls, a few dozen per column, so a single bad round
moves the pooled missed ratio by more than the goal's margin. Defaults 4 rounds x 5 s: ~6 min for
``--modes normal,rt --transports dds`` (each run also spends ~10 s starting, discovering, warming up).

``--load-hogs N``: a controlled load, N busy-loop processes (normal scheduling, not pinned) for the
whole bench, the same for every column, so that "quiet or loaded" can be reproduced; the tables also
print each process's thread wake-ups per cycle (voluntary context switches, /proc status).

``--load-churn``: a controlled load of process churn, a loop of pytest of the node tests
(test_graph_bridge, test_servo_nodes, test_sim_torque_arm: they start and stop node processes all the
time) for the whole bench; the load under which the missed-cycle ratios came out worst.

``--save-runs F.npz`` keeps every run's figures (atomically); ``--from-runs F.npz [G.npz ...]`` runs
nothing and prints the tables again, the rounds of several files pooled. Under the acceptance
block, the missed-cycles goal is also read from the bootstrap interval (met / missed / undecided at
this length), and the echo's interval against itself says whether the run is long enough to tell a
1.5x difference at all: at ~0.01 % missed (rt) that takes far more than the default 4 x 5 s.
Then the ratios again over the rounds whose every run had little host steal time (``--max-steal-us``,
default 5 us per cycle, 0.5 % of a CPU; /proc/stat): CPU time the hypervisor gave to other guests falls on one run
and not on its partners, and the runs with most of it missed most (a 30 s run with 17 us of steal
per cycle missed 0.77 % against the same column's 0.11-0.30 % in quiet rounds). All rounds stay
the acceptance statistic; the undisturbed rounds show what the servo's own code costs.

``--shared-loop`` (the layout of the issue-13 figures since session 10, doc/servo_nodes.md): the
columns interleaved second by second instead of run by run. Each round is one run of one sim
(bench/shared_loop_sim.py) serving every column in turn for ``--segment-s`` (default 1 s; columns 0
1 2, then 0 2 1, ...), each column's node on topics of its own (/<column>/joint_states,
/<column>/effort_controller/commands), all of them alive for the whole run: a burst of host steal or
of another process's work then falls on every column alike instead of on the run it happened to hit.
The states of a segment count for the column served (``--segment-skip-ms``: less its first MS); CPU
and wake-ups per cycle are each process's over the window per state it was served; steal, ksoftirqd,
UDP drops and the sim's own figures (its CPU, stale steps, late ticks, overruns) are the run's. The
servo there runs with stale_timeout SHARED_STALE_TIMEOUT_S, so that its watchdog does not command
the fallback at 200 Hz while it waits (its cycle only compares a stamp's age with it: the same work
whatever the value).

``--breakdown``: instead, the servo node with stage timers (bench/servo_profile_node.py) in the
loop, and where one cycle's time goes (receive+deserialise, mapping, kinematics, law,
limits+checks, serialise, write, other). ``--baseline DIR``: also the servo node of another
checkout (e.g. ``git archive <commit> | tar -x -C DIR``) interleaved, for before/after (with
``--breakdown``: the same stage timers around DIR's servo node).
"""

import argparse
import contextlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Optional

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
from vsa_cubebot_control.transport import runner  # noqa: E402
from vsa_cubebot_control.plotting import pyplot, save_figure  # noqa: E402
from vsa_cubebot_control.output_files import atomic_output  # noqa: E402
from process_cpu import context_switches, cpu_ns, main_thread_cpu_ns  # noqa: E402  (bench/, this script's folder)
GOAL_P99_MS = 1.0
GOAL_MISSED_PERCENT = 0.1


PARTNERS = {
    'echo': [str(REPO / 'bench' / 'loop_echo_node.py')],
    # the same echo again, interleaved as a third column: echo2/echo is the ratios' noise floor
    'echo2': [str(REPO / 'bench' / 'loop_echo_node.py')],
    # the echo + --echo-busy-us of busy CPU before / after each answer: the servo's CPU time without its code
    'echo_busy': [str(REPO / 'bench' / 'loop_echo_node.py')],
    'servo': ['-m', 'vsa_cubebot_control.nodes.cartesian_stiffness_servo'],
    'profiled': [str(REPO / 'bench' / 'servo_profile_node.py')],
    # the servo node of another checkout (--baseline DIR, e.g. the commit before a change), same sim
    'baseline': ['-m', 'vsa_cubebot_control.nodes.cartesian_stiffness_servo'],
    # --breakdown --baseline DIR: the same stage timers around the servo node of DIR
    'profiled_baseline': [str(REPO / 'bench' / 'servo_profile_node.py')],
}
ECHOES = ('echo', 'echo2')
#: the partners --shared-loop can serve in turn (their topics remapped to /<partner>/...)
SHARED_PARTNERS = ('echo', 'echo2', 'echo_busy', 'servo')
#: the bootstrap over rounds: resamples, interval
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_LEVEL = 0.9
#: acceptance goals of issue 13: servo / echo measured side by side in the same session
GOAL_RATIO_MISSED = 1.5
GOAL_RATIO_P99 = 1.5
GOAL_RATIO_CPU = 2.0


def start_hogs(count: int) -> list:
    """``count`` busy-loop processes (normal scheduling, not pinned) that run for the whole bench: a
    controlled load, the same for every column."""
    # (each exits within ~10 ms once this bench is gone, however it ended: no orphaned busy loop)
    spin = 'import os\nparent = os.getppid()\nwhile os.getppid() == parent:\n    for _ in range(200000):\n        pass\n'
    return [subprocess.Popen([sys.executable, '-c', spin], stdin=subprocess.DEVNULL,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for _ in range(count)]


def stop_hogs(hogs: list) -> None:
    for proc in hogs:
        if proc.poll() is None:
            proc.kill()
        proc.wait()


#: --load-churn: node tests that start and stop node processes all the time (the load under which
#: the missed-cycle ratios came out worst), run again and again for the whole bench
CHURN_TESTS = ('test/test_graph_bridge.py', 'test/test_servo_nodes.py', 'test/test_sim_torque_arm.py')


def start_churn() -> subprocess.Popen:
    """A loop of ``pytest CHURN_TESTS`` in a process group of its own (stopped by :func:`stop_churn`;
    the loop also ends within one pytest run once this bench is gone)."""
    loop = ('import os, subprocess, sys\nparent = os.getppid()\nwhile os.getppid() == parent:\n'
            f'    subprocess.call([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *{list(CHURN_TESTS)!r}],'
            ' stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)\n')
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    for key in runner.REAL_TIME_ENV_VARS:
        env.pop(key, None)
    return subprocess.Popen([sys.executable, '-c', loop], cwd=REPO, env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def stop_churn(churn: Optional[subprocess.Popen]) -> None:
    if churn is None:
        return
    try:
        os.killpg(churn.pid, signal.SIGKILL)      # the loop, its pytest and the nodes that pytest started
    except ProcessLookupError:
        pass
    churn.wait()


#: --save-runs / --from-runs: what is kept of each run (the sim's latency file + the CPU figures)
RUN_FIELDS = ('latency_ns', 'missed', 'missed_stamps_ns', 'checked', 'overruns', 'stale_steps', 'stale_checked',
              'late_ticks', 'ticks', 'first_counted_ns', 'cpu_us', 'main_cpu_us', 'sim_cpu_us', 'wakeups',
              'sim_wakeups', 'ksoftirqd_runs', 'ksoftirqd_us', 'udp_drops', 'steal_us')


def save_runs(path: Path, runs: dict, meta: dict) -> None:
    """Every run's figures and the bench's settings in one .npz (written atomically): ``--from-runs``
    prints the tables again, or pools the rounds of several such files."""
    arrays, index = {}, []
    for (mode, partner, tr), rs in runs.items():
        for k, r in enumerate(rs):
            for field in RUN_FIELDS:
                if field in r:
                    arrays[f'{len(index)}/{field}'] = np.asarray(r[field])
            index.append([mode, partner, tr, k])
    arrays['meta'] = np.array(json.dumps({'runs': index, **meta}))

    def write(tmp: str) -> None:
        with open(tmp, 'wb') as fh:
            np.savez(fh, **arrays)
    atomic_output(path, write)


def load_runs(paths: list) -> tuple:
    """(runs, meta) pooled from files of :func:`save_runs`: the rounds of each file in turn, so that
    round k of every column is still one interleaved round. Only the columns every file has are
    pooled (``meta['left_out']``: the others). Errors name the file and what is wrong."""
    runs, metas, left_out = {}, [], set()
    for path in paths:
        try:
            with open(path, 'rb') as fh:
                if fh.read(4) != b'PK\x03\x04':
                    raise ValueError('not an .npz archive (no zip header)')
            with np.load(path, allow_pickle=False) as archive:
                meta = json.loads(str(archive['meta']))
                part = {}
                for i, (mode, partner, tr, _k) in enumerate(meta['runs']):
                    part.setdefault((mode, partner, tr), []).append(
                        {f: archive[f'{i}/{f}'] for f in RUN_FIELDS if f'{i}/{f}' in archive.files})
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise SystemExit(f'--from-runs {path}: not a file of --save-runs ({exc.__class__.__name__}: {exc})')
        counts = {len(v) for v in part.values()}
        if len(counts) != 1:
            raise SystemExit(f'--from-runs {path}: the columns have different numbers of rounds {sorted(counts)}')
        if metas:
            common = set(part) & set(runs)
            if not common:
                raise SystemExit(f'--from-runs {path}: no column in common with {", ".join(map(str, paths[:len(metas)]))} '
                                 f'({sorted(part)} against {sorted(runs)})')
            left_out |= (set(part) | set(runs)) - common
            runs = {k: v for k, v in runs.items() if k in common}
            part = {k: v for k, v in part.items() if k in common}
        for key, rs in part.items():
            runs.setdefault(key, []).extend(rs)
        metas.append(meta)
    seconds = sorted({m['seconds'] for m in metas})
    algorithms = sorted({m['algorithm'] for m in metas})
    busy = sorted({tuple(m['echo_busy_us']) for m in metas if m.get('echo_busy_us')})
    bases = sorted({m['baseline'] for m in metas if m.get('baseline')})
    shared = sorted({m.get('shared_loop') or 0.0 for m in metas})
    meta = {'seconds': seconds[0] if len(seconds) == 1 else float('nan'), 'algorithm': '/'.join(algorithms),
            'echo_busy_us': busy[0] if len(busy) == 1 else None,
            'baseline': ', '.join(bases) or 'the saved runs\' baseline',
            'shared_loop': shared[0] if len(shared) == 1 else float('nan'),
            'load': '; '.join(f'{p}: {m.get("load", "?")}' for p, m in zip(paths, metas)),
            'modes': list(dict.fromkeys(k[0] for k in runs)), 'partners': list(dict.fromkeys(k[1] for k in runs)),
            'transports': list(dict.fromkeys(k[2] for k in runs)), 'left_out': sorted(left_out)}
    return runs, meta


LOOPBACK_URI = 'file://' + str(REPO / 'config' / 'cyclonedds_loopback.xml')
#: what a real-time deployment of a 1 kHz loop sets (see transport/runner.py)
RT_ENV = {runner.RT_ENV_VAR: '20', runner.DMA_LATENCY_ENV_VAR: '0', runner.LOCK_MEMORY_ENV_VAR: '1'}
MODE_COLORS = {'normal': 'tab:orange', 'rt': 'tab:blue', 'rt_pinned': 'tab:green', 'rt_softirq': 'tab:purple'}
#: rt_softirq: the kernel's softirq threads' real-time priority for the run (above the nodes' RT_ENV 20)
KSOFTIRQD_PRIORITY = 50
MODE_TITLES = {
    'normal': 'normal (CFS), no pinning',
    'rt': 'SCHED_FIFO 20 + cpu_dma_latency 0 us + mlockall (VSA_CUBEBOT_RT_PRIORITY=20, '
          'VSA_CUBEBOT_CPU_DMA_LATENCY_US=0, VSA_CUBEBOT_LOCK_MEMORY=1)',
    'rt_pinned': 'rt + one CPU per node (VSA_CUBEBOT_CPU_AFFINITY: sim on the first CPU, servo / echo on the last)',
    'rt_softirq': f'rt + the kernel\'s softirq threads (ksoftirqd/N) at SCHED_FIFO {KSOFTIRQD_PRIORITY} during each run '
                  '(restored after): the loopback receive work the kernel leaves to them then runs ahead of the nodes '
                  'and of any normal-priority load',
}


def udp_receive_drops() -> int:
    """Datagrams the kernel dropped because a UDP socket's receive buffer was full, since boot, all
    sockets of this network namespace (/proc/net/snmp Udp RcvbufErrors); -1 if unreadable."""
    try:
        lines = [line.split() for line in Path('/proc/net/snmp').read_text().splitlines() if line.startswith('Udp:')]
        return int(lines[1][lines[0].index('RcvbufErrors')])
    except (OSError, ValueError, IndexError):
        return -1


def steal_ns() -> int:
    """CPU time the hypervisor gave to others while this VM's CPUs wanted to run (all CPUs, ns, since
    boot; /proc/stat steal, in USER_HZ ticks); -1 if unreadable. A run with much steal was disturbed
    from outside the machine, for every process alike."""
    try:
        fields = Path('/proc/stat').read_text().split('\n', 1)[0].split()
        return int(fields[8]) * 1_000_000_000 // os.sysconf('SC_CLK_TCK')
    except (OSError, ValueError, IndexError):
        return -1


def ksoftirqd_schedstat() -> tuple:
    """(CPU time ns, times run) of all ksoftirqd threads so far (/proc/<pid>/schedstat): softirq
    work the kernel left to those threads instead of running it where it was raised."""
    ns = runs = 0
    for pid in ksoftirqd_pids():
        try:
            fields = Path(f'/proc/{pid}/schedstat').read_text().split()
            ns, runs = ns + int(fields[0]), runs + int(fields[2])
        except (OSError, ValueError, IndexError):
            pass
    return ns, runs


def ksoftirqd_pids() -> list:
    """PIDs of the kernel's per-CPU softirq threads (/proc/<pid>/comm ksoftirqd/N)."""
    pids = []
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit():
            try:
                if (entry / 'comm').read_text().startswith('ksoftirqd/'):
                    pids.append(int(entry.name))
            except OSError:          # (gone meanwhile)
                pass
    return pids


class SoftirqPriority:
    """For a ``with`` block: ksoftirqd at SCHED_FIFO KSOFTIRQD_PRIORITY, each thread's own policy and
    priority restored at the end, however the block ends; ``note`` says why not, if it could not."""

    def __enter__(self) -> 'SoftirqPriority':
        self.saved, self.note = [], ''
        pids = ksoftirqd_pids()
        if not pids:
            self.note = 'rt_softirq: no ksoftirqd thread found in /proc'
        for pid in pids:
            try:
                saved = (pid, os.sched_getscheduler(pid), os.sched_getparam(pid))
                os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(KSOFTIRQD_PRIORITY))
                self.saved.append(saved)
            except OSError as exc:
                self.note = f'rt_softirq: ksoftirqd (pid {pid}) not raised to SCHED_FIFO {KSOFTIRQD_PRIORITY}: {exc}'
        return self

    def __exit__(self, *_exc) -> None:
        for pid, policy, param in self.saved:
            try:
                os.sched_setscheduler(pid, policy, param)
            except OSError:
                pass


def runner_ready_mark() -> str:
    from vsa_cubebot_control.launcher import READY_MARK   # what run_node logs once the node is built
    return READY_MARK


#: the node processes of the loop running now
LOOP_CHILDREN: list = []


def node_envs(mode: str, args: argparse.Namespace) -> tuple:
    """(the sim's, the partners') environment of one loop run: a random ROS_DOMAIN_ID, the DDS
    configuration, this checkout on PYTHONPATH, ``mode``'s real-time settings and pinning."""
    env = dict(os.environ)
    for key in runner.REAL_TIME_ENV_VARS:
        env.pop(key, None)
    if mode in ('rt', 'rt_pinned', 'rt_softirq'):
        env.update(RT_ENV)
    env['ROS_DOMAIN_ID'] = str(random.SystemRandom().randint(1, 200))
    # both backends on loopback (the dds default; rmw reads it too), or --dds-config
    env['CYCLONEDDS_URI'] = 'file://' + str(args.dds_config.resolve()) if args.dds_config else LOOPBACK_URI
    env['PYTHONPATH'] = str(REPO) + os.pathsep + env.get('PYTHONPATH', '')
    sim_env, other_env = dict(env), dict(env)
    if mode == 'rt_pinned':        # one CPU each: the sim on the first, the partner(s) on the last
        cpus = sorted(os.sched_getaffinity(0))
        sim_env[runner.AFFINITY_ENV_VAR], other_env[runner.AFFINITY_ENV_VAR] = str(cpus[0]), str(cpus[-1])
    return sim_env, other_env


def open_logs(out_dir: str, names) -> dict:
    """{name: a log file in out_dir} for the node processes' stdout and stderr."""
    # streamed: the children's live stdout/stderr, read back after the run (not an output file)
    return {name: open(os.path.join(out_dir, f'{name}.log'), 'w+') for name in names}


def wait_started(procs: dict, logs: dict, timeout_s: float = 120.0) -> None:
    """Until every process of {name: Popen} has logged that its node is built (run_node's ready mark),
    one of them has exited, or ``timeout_s`` (start-up: imports, discovery, on a loaded machine)."""
    def started(name: str) -> bool:
        with open(logs[name].name) as fh:
            return runner_ready_mark() in fh.read()
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not all(started(n) for n in procs):
        time.sleep(0.2)
        if any(p.poll() is not None for p in procs.values()):
            break


def stop_nodes(nodes: list) -> tuple:
    """Stop (name, process, log file) in that order (SIGTERM, then SIGKILL after 20 s); (errors, notes):
    the exit errors with the log's tail, and the real-time settings the nodes refused (by variable)."""
    errors, notes = [], set()
    for name, proc, log in nodes:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.seek(0)
        text = log.read()
        log.close()
        if proc.returncode != 0:
            errors.append(f'{name} exited with {proc.returncode}: {text[-2000:]}')
        notes.update(line.split(']: ', 1)[-1] for line in text.splitlines()   # refusals name the variable
                     if any(f']: {var}=' in line for var in runner.REAL_TIME_ENV_VARS))
    return errors, notes


def window_counters(procs: dict) -> dict:
    """A snapshot of what the tables read over a run's window: each process's CPU time (all threads and
    the main thread, ns) and thread wake-ups, and the machine's ksoftirqd (ns, runs), UDP receive drops
    and steal time (ns; -1 where unreadable)."""
    return {'cpu_ns': {n: cpu_ns(p.pid) for n, p in procs.items()},
            'main_ns': {n: main_thread_cpu_ns(p.pid) for n, p in procs.items()},
            'wakeups': {n: context_switches(p.pid) for n, p in procs.items()},
            'ksoftirqd': ksoftirqd_schedstat(), 'udp_drops': udp_receive_drops(), 'steal_ns': steal_ns()}


def measure_window(procs: dict, seconds: float) -> Optional[dict]:
    """Wait ``seconds`` while every process of {name: Popen} runs; what :func:`window_counters` read grew
    by over that window, with its wall time (``wall_s``) and wall-clock ends (``window_ns``: the sim's
    stamps are wall-clock ns). None if a process had exited before the window began."""
    def alive() -> bool:
        return all(p.poll() is None for p in procs.values())
    if not alive():
        return None
    t0, w0 = time.monotonic(), time.time_ns()
    a = window_counters(procs)
    end = t0 + seconds
    while time.monotonic() < end and alive():
        time.sleep(min(0.5, max(0.0, end - time.monotonic())))
    b = window_counters(procs)
    wall, w1 = time.monotonic() - t0, time.time_ns()

    def grown(key: str) -> float:                       # (-1: unreadable at either end)
        return b[key] - a[key] if min(a[key], b[key]) >= 0 else float('nan')
    return {'wall_s': wall, 'window_ns': (w0, w1), 'steal_ns': grown('steal_ns'), 'udp_drops': grown('udp_drops'),
            'ksoftirqd_ns': b['ksoftirqd'][0] - a['ksoftirqd'][0], 'ksoftirqd_runs': b['ksoftirqd'][1] - a['ksoftirqd'][1],
            **{key: {n: b[key][n] - a[key][n] for n in procs} for key in ('cpu_ns', 'main_ns', 'wakeups')}}


def run_loop(partner: str, mode: str, transport: str, args: argparse.Namespace, progress: str) -> dict:
    """One closed loop (torque_arm_sim + ``partner``, both on ``transport``); the sim's latency counters."""
    sim_env, other_env = node_envs(mode, args)
    out_dir = tempfile.mkdtemp(prefix='bench_servo_loop_')
    lat_file = os.path.join(out_dir, 'latency.npz')
    if partner in ('baseline', 'profiled_baseline'):
        other_env['PYTHONPATH'] = str(Path(args.baseline).resolve()) + os.pathsep + os.environ.get('PYTHONPATH', '')
    if partner == 'profiled_baseline':
        other_env['VSA_CUBEBOT_PROFILE_TREE'] = str(Path(args.baseline).resolve())
    logs = open_logs(out_dir, ('sim', 'other'))
    sim = subprocess.Popen([sys.executable, '-m', 'vsa_cubebot_control.nodes.torque_arm_sim', '--transport', transport,
                            '--ros-args', '-p', f'latency_file:={lat_file}', '-p', 'latency_skip_s:=1.0'],
                           env=sim_env, cwd=REPO, stdout=logs['sim'], stderr=subprocess.STDOUT, text=True)
    servo_params = [f'algorithm:={args.algorithm}', *args.servo_param]
    profile_file = os.path.join(out_dir, 'profile.npz')
    cmd = PARTNERS[partner] + ['--transport', transport]
    if partner in ('profiled', 'profiled_baseline'):
        cmd += ['--profile-file', profile_file]
    if partner == 'echo_busy':
        before, after = args.echo_busy_us
        cmd += ['--ros-args', '-p', f'busy_us:={before}', '-p', f'busy_after_us:={after}']
    elif partner not in ECHOES:
        cmd += ['--ros-args'] + [a for p in servo_params for a in ('-p', p)]
    # `python -m` puts the working directory first on sys.path: run each node from its own tree
    tree = Path(args.baseline).resolve() if partner in ('baseline', 'profiled_baseline') else REPO
    other = subprocess.Popen([sys.executable] + cmd, env=other_env, cwd=tree, stdout=logs['other'],
                             stderr=subprocess.STDOUT, text=True)
    LOOP_CHILDREN[:] = [sim, other]          # (killed by main() if the bench is stopped mid-run)
    print(f'{progress} {mode:9s} {partner:5s} {transport:3s}: domain {sim_env["ROS_DOMAIN_ID"]}, start-up + 1 s warm-up + '
          f'{args.seconds:.0f} s ...', end='', flush=True)

    wait_started({'sim': sim, 'other': other}, logs)
    time.sleep(2.5)                                          # discovery + the sim's 1 s warm-up
    window = measure_window({'sim': sim, 'other': other}, args.seconds)
    # the sim (which does the bookkeeping) stops first: stopping the servo first left the sim counting
    # ~100-250 unanswered states during the servo's shutdown, 1-2 % of a 10 s run
    errors, notes = stop_nodes([('sim', sim, logs['sim']), (partner, other, logs['other'])])
    if errors or not os.path.exists(lat_file):
        raise SystemExit('\n'.join(errors) or 'no latency file written')
    with np.load(lat_file) as archive:
        raw = dict(archive)
    if partner in ('profiled', 'profiled_baseline'):
        if not os.path.exists(profile_file):
            raise SystemExit('the profiled servo wrote no profile')
        with np.load(profile_file) as archive:
            raw['profile'] = dict(archive)
    shutil.rmtree(out_dir, ignore_errors=True)
    if window and int(raw['checked']) and int(raw['first_counted_ns']):
        # CPU time per joint state the sim published (each one is a cycle of the partner): under
        # load the sim publishes fewer than 1000 per s, so per-second CPU would flatter the slower loop
        rate = int(raw['checked']) / max((window['window_ns'][1] - int(raw['first_counted_ns'])) * 1e-9, 1e-3)
        cycles = rate * window['wall_s']                # the window's cycles at that rate
        raw.update(cpu_us=window['cpu_ns']['other'] / cycles * 1e-3, sim_cpu_us=window['cpu_ns']['sim'] / cycles * 1e-3,
                   main_cpu_us=window['main_ns']['other'] / cycles * 1e-3, steal_us=window['steal_ns'] / cycles * 1e-3,
                   wakeups=window['wakeups']['other'] / cycles, sim_wakeups=window['wakeups']['sim'] / cycles,
                   udp_drops=window['udp_drops'], ksoftirqd_runs=window['ksoftirqd_runs'] / cycles * 1000.0,
                   ksoftirqd_us=window['ksoftirqd_ns'] / cycles * 1e-3)
    missed = 100.0 * int(raw['missed']) / max(int(raw['checked']), 1)
    print(f' {int(raw["checked"])} cycles, {missed:.3f} % missed', flush=True)
    raw['notes'] = notes
    return raw


#: --shared-loop: each partner's topics, /<partner>/..., as bench/shared_loop_sim.py serves them
SHARED_TOPICS = ('/joint_states', '/effort_controller/commands')
#: --shared-loop: the servo's stale_timeout (s) there: while another partner is served, its joint
#: states stop, and the watchdog (period stale_timeout / 10, 5 ms by default) would command the fallback
#: at 200 Hz on the CPU the served partner runs on. Its cycle does the same work whatever the value (one
#: comparison of the state's age; the watchdog timer is reset on every state whatever its period)
SHARED_STALE_TIMEOUT_S = 3600.0
#: --shared-loop: the longest run (s, all partners), well within the sim's LATENCY_CAPACITY stamps at 1 kHz
SHARED_MAX_SECONDS = 180.0


def run_shared_loop(partners: list, mode: str, transport: str, args: argparse.Namespace, progress: str) -> dict:
    """One sim (bench/shared_loop_sim.py) serving all ``partners`` in turn, ``args.segment_s`` each, for
    ``args.seconds`` per partner; {partner: figures as :func:`run_loop` gives them}, from
    :func:`split_shared_run`. Every partner process lives for the whole run; CPU, wake-ups and steal are
    read over the same window for all of them."""
    sim_env, other_env = node_envs(mode, args)
    out_dir = tempfile.mkdtemp(prefix='bench_servo_loop_shared_')
    lat_file = os.path.join(out_dir, 'latency.npz')
    names = ['sim'] + list(partners)
    logs = open_logs(out_dir, names)
    listing = '[' + ','.join(f"'{p}'" for p in partners) + ']'
    procs = {'sim': subprocess.Popen(
        [sys.executable, str(REPO / 'bench' / 'shared_loop_sim.py'), '--transport', transport, '--ros-args',
         '-p', f'latency_file:={lat_file}', '-p', 'latency_skip_s:=1.0', '-p', f'partners:={listing}',
         '-p', f'segment_s:={args.segment_s}'],
        env=sim_env, cwd=REPO, stdout=logs['sim'], stderr=subprocess.STDOUT, text=True)}
    for partner in partners:
        if partner not in SHARED_PARTNERS:
            raise SystemExit(f'--shared-loop serves {", ".join(SHARED_PARTNERS)}, not {partner}')
        cmd = PARTNERS[partner] + ['--transport', transport, '--ros-args', '-r', f'__node:=loop_{partner}']
        cmd += [a for topic in SHARED_TOPICS for a in ('-r', f'{topic}:=/{partner}{topic}')]
        if partner == 'echo_busy':
            before, after = args.echo_busy_us
            cmd += ['-p', f'busy_us:={before}', '-p', f'busy_after_us:={after}']
        elif partner not in ECHOES:
            params = [f'algorithm:={args.algorithm}', f'stale_timeout:={SHARED_STALE_TIMEOUT_S}', *args.servo_param]
            cmd += [a for p in params for a in ('-p', p)]
        procs[partner] = subprocess.Popen([sys.executable] + cmd, env=other_env, cwd=REPO, stdout=logs[partner],
                                          stderr=subprocess.STDOUT, text=True)
    LOOP_CHILDREN[:] = list(procs.values())
    total = args.seconds * len(partners)
    print(f'{progress} {mode:9s} shared {"+".join(partners)} {transport:3s}: domain {sim_env["ROS_DOMAIN_ID"]}, '
          f'start-up + 1 s warm-up + {total:.0f} s ({args.segment_s:g} s each in turn) ...', end='', flush=True)

    wait_started(procs, logs)
    # discovery + warm-up; then a whole number of rotations (each partner once per K segments) from here
    time.sleep(2.5 + len(partners) * args.segment_s)
    window = measure_window(procs, total)
    errors, notes = stop_nodes([(name, procs[name], logs[name]) for name in names])   # the sim first
    if errors or window is None or not os.path.exists(lat_file):
        raise SystemExit('\n'.join(errors) or 'no latency file written (a node stopped before the window)')
    with np.load(lat_file) as archive:
        record = dict(archive)
    shutil.rmtree(out_dir, ignore_errors=True)
    split = split_shared_run(record, window['window_ns'], args.segment_skip_ms * 1_000_000)
    cycles = max(sum(split[p]['served'] for p in partners), 1)
    for partner in partners:            # a process's figures per state it was served; the machine's per state
        r = split[partner]
        served = max(r['served'], 1)
        r.update(cpu_us=window['cpu_ns'][partner] / served * 1e-3, main_cpu_us=window['main_ns'][partner] / served * 1e-3,
                 wakeups=window['wakeups'][partner] / served, sim_cpu_us=window['cpu_ns']['sim'] / cycles * 1e-3,
                 sim_wakeups=window['wakeups']['sim'] / cycles, steal_us=window['steal_ns'] / cycles * 1e-3,
                 udp_drops=window['udp_drops'], ksoftirqd_us=window['ksoftirqd_ns'] / cycles * 1e-3,
                 ksoftirqd_runs=window['ksoftirqd_runs'] / cycles * 1000.0, notes=notes)
    print(' ' + ', '.join(f'{p} {split[p]["checked"]} cycles {100.0 * split[p]["missed"] / max(split[p]["checked"], 1):.3f} %'
                          for p in partners) + ' missed', flush=True)
    return split


def split_shared_run(record: dict, window: tuple, skip_ns: int) -> dict:
    """{partner: figures} of one shared run (the latency file of bench/shared_loop_sim.py): every state
    stamped inside ``window`` (wall ns) belongs to the partner served at that time; the first ``skip_ns``
    of each segment are left out (a partner's first states after its idle wait). A state is missed
    when no command computed from it or from a newer state of the same partner arrived within the
    deadline, as the sim counts it; latency samples go with the state they answer."""
    for key in ('published_ns', 'latency_ns', 'latency_source_ns', 'segment_start_ns', 'segment_partner', 'partners'):
        if key not in record:
            raise SystemExit(f'the shared sim\'s latency file has no {key!r}')
    capacity = int(record['capacity'])
    if max(record['published_ns'].size, record['latency_ns'].size) >= capacity:
        raise SystemExit(f'the shared sim kept only its first {capacity} stamps: a shorter run (--seconds) is needed')
    partners = [str(p) for p in record['partners']]
    deadline = int(record['deadline_ns'])
    starts, owner = record['segment_start_ns'].astype(np.int64), record['segment_partner'].astype(np.int64)

    def segment_of(stamps: np.ndarray) -> np.ndarray:
        return np.searchsorted(starts, stamps, side='right') - 1          # -1: before the first switch

    lo, hi = window
    states = record['published_ns'].astype(np.int64)
    states = states[(states >= lo) & (states <= hi - deadline)]       # (each one had its whole deadline)
    seg = segment_of(states)
    states, seg = states[seg >= 0], seg[seg >= 0]
    served_by = owner[seg]
    warm = states - starts[seg] >= skip_ns
    source = record['latency_source_ns'].astype(np.int64)
    arrival = source + record['latency_ns'].astype(np.int64)
    src_seg = segment_of(source)
    out = {}
    for k, partner in enumerate(partners):
        mine = (src_seg >= 0) & (owner[np.maximum(src_seg, 0)] == k)
        order = np.argsort(source[mine], kind='stable')
        src, arr = source[mine][order], arrival[mine][order]
        counted = states[(served_by == k) & warm]
        answered = np.full(counted.shape, np.iinfo(np.int64).max)     # the first answer's arrival (ns)
        if src.size:
            first_answer = np.minimum.accumulate(arr[::-1])[::-1]      # earliest arrival of a source >= src[i]
            at = np.searchsorted(src, counted, side='left')
            has = at < src.size
            answered[has] = first_answer[at[has]]
        late = answered - counted > deadline
        counted_set = np.isin(src, counted)
        out[partner] = {'latency_ns': (arr - src)[counted_set], 'missed': int(late.sum()),
                        'missed_stamps_ns': counted[late], 'checked': int(counted.size),
                        'served': int(np.count_nonzero(served_by == k)),
                        'overruns': int(record['overruns']), 'stale_steps': int(record['stale_steps']),
                        'stale_checked': int(record['stale_checked']), 'late_ticks': int(record['late_ticks']),
                        'ticks': int(record['ticks']), 'first_counted_ns': int(lo),
                        'idle_commands': int(record['idle_commands'][k]) if 'idle_commands' in record else -1}
    return out


def stall_sizes(missed_stamps_ns) -> list:
    """Missed cycles per stall of one run, in time order: misses within 1.5 periods (1.5 ms) of each
    other belong to one stall (a stall of d ms ~ d misses)."""
    stamps = np.sort(np.asarray(missed_stamps_ns, dtype=np.int64))
    if not stamps.size:
        return []
    starts = np.flatnonzero(np.diff(stamps, prepend=stamps[0] - 10**9) > 1_500_000)
    return np.diff(np.append(starts, stamps.size)).tolist()


def pooled(runs: list) -> dict:
    """Figures of several runs of one configuration: counts summed, latency samples pooled."""
    total = lambda key: sum(int(r[key]) for r in runs)   # noqa: E731
    checked = total('checked')
    lat_ms = np.concatenate([r['latency_ns'] for r in runs]) * 1e-6
    if lat_ms.size == 0 or checked == 0:
        raise SystemExit('no commands were measured')
    p50, p99, pmax = np.percentile(lat_ms, [50, 99, 100])
    sizes = sorted((n for r in runs for n in stall_sizes(r['missed_stamps_ns'])), reverse=True)
    per_run = ' '.join(f'{100.0 * int(r["missed"]) / max(int(r["checked"]), 1):.2f}' for r in runs)

    def mean(key: str) -> float:          # (a figure older saved runs lack: nan)
        values = [float(r[key]) for r in runs if key in r]
        return float(np.mean(values)) if values else float('nan')
    drops = [float(r['udp_drops']) for r in runs if 'udp_drops' in r]
    return {'udp_drops': float(np.sum(drops)) if drops else float('nan'),
            'ksoftirqd_runs': mean('ksoftirqd_runs'), 'ksoftirqd_us': mean('ksoftirqd_us'), 'cpu_us': mean('cpu_us'),
            'main_cpu_us': mean('main_cpu_us'), 'steal_us': mean('steal_us'), 'wakeups': mean('wakeups'),
            'sim_wakeups': mean('sim_wakeups'), 'sim_cpu_us': mean('sim_cpu_us'),
            'cycles': checked, 'p50': p50, 'p99': p99, 'max': pmax,
            'missed': 100.0 * total('missed') / checked, 'per_run': per_run,
            'late_answers': 100.0 * np.count_nonzero(lat_ms > 1.0) / checked,
            'never': 100.0 * max(checked - lat_ms.size, 0) / checked,
            'stale': 100.0 * total('stale_steps') / max(total('stale_checked'), 1),
            'late_ticks': 100.0 * total('late_ticks') / max(total('ticks'), 1), 'overruns': total('overruns'),
            'stalls': len(sizes), 'longest': ' '.join(str(v) for v in sizes[:4]), 'lat_ms': lat_ms}


def flat_runs(items: list) -> list:
    """The runs of a list of runs and/or lists of runs (a round of the echo floor: echo and echo2)."""
    out = []
    for item in items:
        out.extend(item if isinstance(item, list) else [item])
    return out


def missed_fraction(runs: list) -> float:
    """Pooled missed-cycle fraction of runs (misses summed over cycles summed), as :func:`pooled`."""
    runs = flat_runs(runs)
    return sum(int(r['missed']) for r in runs) / max(sum(int(r['checked']) for r in runs), 1)


def pooled_p99(runs: list) -> float:
    """p99 (ms) of the pooled latency samples of runs, as :func:`pooled`."""
    runs = flat_runs(runs)
    return float(np.percentile(np.concatenate([r['latency_ns'] for r in runs]) * 1e-6, 99))


def safe_ratio(a: float, b: float) -> float:
    return a / b if b else (float('inf') if a else float('nan'))


def round_ratios(num: list, den: list, stat) -> list:
    """stat(num round) / stat(den round) per round (the runs of one round were interleaved)."""
    return [safe_ratio(stat([a]), stat([b])) for a, b in zip(num, den)]


def bootstrap_interval(num: list, den: list, stat, seed: int = 13) -> tuple:
    """BOOTSTRAP_LEVEL interval of the pooled stat(num) / stat(den) when the rounds are resampled with
    replacement (a round's two runs stay together): how far the pooled ratio moves with the rounds."""
    rng = np.random.default_rng(seed)
    k = min(len(num), len(den))
    values = []
    for _ in range(BOOTSTRAP_RESAMPLES if stat is missed_fraction else BOOTSTRAP_RESAMPLES // 4):
        pick = rng.integers(0, k, k)
        values.append(safe_ratio(stat([num[i] for i in pick]), stat([den[i] for i in pick])))
    values = np.array(values, dtype=float)
    values = values[~np.isnan(values)]
    if values.size == 0:
        return float('nan'), float('nan')
    tail = (1.0 - BOOTSTRAP_LEVEL) / 2.0
    # (no interpolation between order statistics: a resample without a miss in the echo's runs is inf)
    return float(np.quantile(values, tail, method='lower')), float(np.quantile(values, 1.0 - tail, method='higher'))


def uncertainty_lines(a: list, b: list, label: str) -> tuple:
    """Figures that show how far a ratio of pooled figures (runs a over runs b, round by round) can
    be trusted: per-round ratios, their median, a bootstrap interval over rounds. Returns (lines,
    the missed-cycles interval), the interval for :func:`decision_lines`."""
    lines = []
    for title, stat in (('missed cycles', missed_fraction), ('p99 latency', pooled_p99)):
        per = round_ratios(a, b, stat)
        lo, hi = bootstrap_interval(a, b, stat)
        if stat is missed_fraction:
            missed = (lo, hi)
        finite = [v for v in per if np.isfinite(v)]
        med = f'{np.median(finite):.2f}' if finite else 'n/a'
        lines.append(f'    {label} {title}: per round {" ".join(f"{v:.2f}" if not np.isnan(v) else "0/0" for v in per)}; median {med}; '
                     f'bootstrap {100 * BOOTSTRAP_LEVEL:.0f}% interval of the pooled ratio over rounds '
                     f'[{lo:.2f}, {hi:.2f}]')
    return lines, missed


def plot(results: dict, path: Path, algorithm: str) -> None:
    """Complementary CDF of the command latency per configuration, with the 1 ms deadline."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    # line style per (partner, transport): solid servo, dashed echo, dash-dot echo2 on dds; thinner on rclpy
    styles = {'servo': '-', 'echo': '--', 'echo2': '-.', 'echo_busy': ':'}
    for (mode, partner, transport), fig_ in results.items():
        lat = np.sort(fig_['lat_ms'])
        ccdf = 1.0 - np.arange(lat.size) / lat.size
        ax.step(lat, ccdf, where='post', label=f'{partner} {transport}, {mode}: {fig_["missed"]:.3f} % missed',
                linestyle=styles.get(partner, ':'), linewidth=1.5 if transport == 'dds' else 0.8,
                color=MODE_COLORS[mode])
    ax.axvline(1.0, color='k', linewidth=0.8)
    ax.axhline(GOAL_MISSED_PERCENT / 100.0, color='r', linewidth=0.8, linestyle=':')
    ax.text(1.05, 2e-1, '1 ms deadline', fontsize=8)
    ax.text(0.06, GOAL_MISSED_PERCENT / 100.0 * 1.3, '0.1 % goal', fontsize=8, color='r')
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xlim(0.05, 30)
    ax.set_ylim(1e-5, 1.5)
    ax.set_xlabel('command latency: command arrival at the sim - joint-state stamp (ms)')
    ax.set_ylabel('fraction of commands later than x')
    transports = ' and '.join(dict.fromkeys('rclpy' if k[2] == 'ros' else k[2] for k in results))
    ax.set_title(f'servo ({algorithm}) vs zero-compute echo, K-1607 sim, {transports}, 1 kHz', fontsize=10)
    ax.legend(fontsize=8, loc='lower left')
    ax.grid(True, which='both', alpha=0.3)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=120, bbox_inches='tight')


def print_breakdown(runs: list, mode: str) -> None:
    """Per-stage cost of one servo cycle (exclusive times, us), pooled over the profiled runs."""
    times = np.concatenate([r['profile']['times_ns'] for r in runs]) * 1e-3
    hooks = np.concatenate([r['profile']['hooks'] for r in runs])
    stages = [str(v) for v in runs[0]['profile']['stages']]
    hook_us = float(np.mean([float(r['profile']['hook_cost_ns']) for r in runs])) * 1e-3
    total = times.sum(axis=1)
    print()
    print(f'per-cycle cost breakdown, servo node in the loop, scheduling {mode}: {times.shape[0]} cycles '
          f'({len(runs)} run(s)); exclusive wall time per stage (us)')
    print(f'{"stage":24s} {"median":>8s} {"mean":>8s} {"p99":>8s} {"share of mean":>14s}')
    for k, name in enumerate(stages):
        col = times[:, k]
        print(f'{name:24s} {np.median(col):8.1f} {col.mean():8.1f} {np.percentile(col, 99):8.1f} '
              f'{100.0 * col.mean() / total.mean():13.1f}%')
    print(f'{"cycle total":24s} {np.median(total):8.1f} {total.mean():8.1f} {np.percentile(total, 99):8.1f}')
    print(f'(the timers themselves: {hooks.mean():.0f} per cycle x ~{hook_us:.2f} us = ~{hooks.mean() * hook_us:.1f} us '
          f'of the total, spread over the stages; receive+deserialise starts at the take, after the wake-up)')
    if all('gc_ns' in r['profile'] for r in runs):
        gen = np.concatenate([r['profile']['gc_generation'] for r in runs])
        ns = np.concatenate([r['profile']['gc_ns'] for r in runs]) * 1e-3
        inside = np.concatenate([r['profile']['gc_in_cycle'] for r in runs])
        parts = []
        for g in range(3):
            sel = gen == g
            if sel.any():
                parts.append(f'gen {g}: {int(sel.sum())} ({int((sel & inside).sum())} inside a cycle), median '
                             f'{np.median(ns[sel]):.0f} us, max {ns[sel].max():.0f} us')
        print('garbage collections in the node over the whole run (start-up included): ' + ('; '.join(parts) or 'none'))


def busy_pair(text: str) -> tuple:
    """``--echo-busy-us BEFORE,AFTER`` (or one figure: before only) -> (before, after) us, each 0..900."""
    try:
        values = [float(v) for v in text.split(',')]
    except ValueError:
        values = []
    if len(values) == 1:
        values.append(0.0)
    if len(values) != 2 or not all(0.0 <= v <= 900.0 for v in values) or sum(values) > 900.0:
        raise argparse.ArgumentTypeError(f'{text!r}: BEFORE,AFTER in us, each 0 to 900, both within one 1 ms cycle')
    return tuple(values)


def busy_label(busy) -> str:
    """'15 us busy before and 35 after each answer' of a (before, after) pair (saved runs: a list)."""
    try:
        before, after = busy
    except (TypeError, ValueError):
        return 'busy time unknown'
    return f'{before:g} us busy before and {after:g} after each answer'


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=5.0, help='measured duration of each loop run (s)')
    parser.add_argument('--rounds', type=int, default=4, help='runs per configuration, interleaved (>= 1); '
                        'the bootstrap interval over rounds needs several')
    parser.add_argument('--modes', default='normal,rt,rt_pinned', help="comma list of 'normal' (default "
                        "scheduling), 'rt' (SCHED_FIFO 20 + /dev/cpu_dma_latency 0 + mlockall; needs root), "
                        "'rt_pinned' (rt + one CPU per node) and 'rt_softirq' (rt + ksoftirqd at SCHED_FIFO "
                        f"{KSOFTIRQD_PRIORITY} during each run, restored after; needs root)")
    parser.add_argument('--algorithm', default='jacobian_transpose', help='servo law')
    parser.add_argument('--transports', default=None,
                        help="comma list of 'dds' and 'ros' (rclpy); default dds,ros where rclpy imports, else dds")
    parser.add_argument('--partners', default='echo,servo,echo2', help="comma list of 'echo', 'servo', "
                        "'echo2' (the echo again: echo2/echo is the ratios' noise floor) and 'echo_busy' (the echo "
                        "+ --echo-busy-us of busy CPU per answer: the servo's CPU time without its code)")
    parser.add_argument('--echo-busy-us', type=busy_pair, default=(15.0, 35.0), metavar='BEFORE,AFTER',
                        help="echo_busy's busy time before and after each answer (us; default 15,35: about the "
                        "servo's extra latency at p50 and its CPU per cycle over the echo's)")
    parser.add_argument('--servo-param', action='append', default=[], metavar='NAME:=VALUE',
                        help='extra servo parameter (repeatable), e.g. diagnostics_rate_hz:=1.0')
    parser.add_argument('--breakdown', action='store_true', help='only the per-cycle cost breakdown: the servo '
                        'node with stage timers (bench/servo_profile_node.py) in the loop, --rounds runs per mode')
    parser.add_argument('--baseline', metavar='DIR', help='also run the servo node of the checkout in DIR (e.g. '
                        '`git archive <commit> | tar -x -C DIR`), interleaved with the others: before vs after')
    parser.add_argument('--shared-loop', action='store_true',
                        help='one sim per round serving all partners in turn, --segment-s each '
                        '(bench/shared_loop_sim.py), all partner processes alive for the whole run: disturbances '
                        'fall on every partner alike, not on one run')
    parser.add_argument('--segment-s', type=float, default=1.0, metavar='S',
                        help='--shared-loop: how long each partner is served in turn (s, default %(default)s)')
    parser.add_argument('--segment-skip-ms', type=float, default=0.0, metavar='MS',
                        help='--shared-loop: states of the first MS of each segment are not counted '
                        '(default %(default)s)')
    parser.add_argument('--max-steal-us', type=float, default=MAX_STEAL_US, metavar='US',
                        help='the acceptance block also gives the ratios over the rounds whose every run had at most '
                        'this much host steal time per cycle (us, all CPUs; default %(default)s)')
    parser.add_argument('--load-hogs', type=int, default=0, metavar='N',
                        help='a controlled load: N busy-loop processes (normal scheduling, not pinned) running for '
                        'the whole bench, the same for every column (default 0)')
    parser.add_argument('--load-churn', action='store_true',
                        help='a controlled load of process churn: pytest of ' + ', '.join(CHURN_TESTS) + ' again and '
                        'again for the whole bench (they start and stop node processes all the time)')
    parser.add_argument('--dds-config', type=Path, metavar='FILE.xml',
                        help='the Cyclone DDS configuration of both nodes (default: config/cyclonedds_loopback.xml)')
    parser.add_argument('--save-runs', type=Path, metavar='FILE.npz',
                        help="keep every run's figures (written atomically), for --from-runs")
    parser.add_argument('--from-runs', type=Path, nargs='+', metavar='FILE.npz',
                        help='run nothing: print the tables of runs kept by --save-runs; several files: their '
                        'rounds pooled (each file\'s rounds stay interleaved rounds)')
    parser.add_argument('--plot', type=Path, default=REPO / 'out' / 'bench_servo_loop_latency.png',
                        help='latency CCDF plot (PNG)')
    args = parser.parse_args()
    # SIGTERM (timeout, kill) unwinds like Ctrl-C: the hogs, the churn and ksoftirqd's priority are
    # undone by their `finally` / `with` blocks (only SIGKILL leaves ksoftirqd at SCHED_FIFO)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))
    if args.from_runs:
        runs, meta = load_runs(args.from_runs)
        args.seconds, args.algorithm, args.load_hogs, args.baseline = meta['seconds'], meta['algorithm'], 0, meta['baseline']
        args.echo_busy_us = meta['echo_busy_us']
        args.shared_loop, args.segment_s = bool(meta['shared_loop']), meta['shared_loop']   # (nan: files differ)
        print(f'runs of {", ".join(str(p) for p in args.from_runs)} (load: {meta["load"]})')
        if meta['left_out']:
            print('not in every file, left out: ' + ', '.join(' '.join(k) for k in meta['left_out']))
        return report(args, runs, meta['modes'], meta['partners'], meta['transports'], set(), time.monotonic())
    from vsa_cubebot_control.transport.select import rclpy_available
    have_ros = rclpy_available()
    transports = [t.strip() for t in (args.transports or ('dds,ros' if have_ros else 'dds')).split(',') if t.strip()]
    partners = [p.strip() for p in args.partners.split(',') if p.strip()]
    if args.breakdown:
        partners = ['profiled'] + (['profiled_baseline'] if args.baseline else [])
    elif args.baseline and 'baseline' not in partners:
        partners.append('baseline')
    modes = [m.strip() for m in args.modes.split(',') if m.strip()]
    if not modes or any(m not in MODE_TITLES for m in modes) or args.rounds < 1 or not args.seconds > 0 \
            or not transports or any(t not in ('dds', 'ros') for t in transports) \
            or not partners or any(p not in PARTNERS for p in partners):
        parser.error(f"--modes takes {', '.join(MODE_TITLES)}; --transports dds, ros; --partners {', '.join(PARTNERS)}; "
                     "--rounds >= 1; --seconds > 0")
    if args.load_hogs < 0:
        parser.error('--load-hogs takes a count >= 0')
    if 'ros' in transports and not have_ros:
        parser.error('--transports ros: rclpy does not import (source ROS 2 first, e.g. bash tools/with_ros2.sh ...)')
    if not have_ros:
        print('(rclpy does not import here: dds columns only; run through tools/with_ros2.sh for the rclpy columns)')
    if args.shared_loop and (args.breakdown or args.baseline or any(p not in SHARED_PARTNERS for p in partners)
                             or not 0.01 <= args.segment_s <= args.seconds or not 0 <= args.segment_skip_ms < 1e3 * args.segment_s
                             or args.seconds * len(partners) > SHARED_MAX_SECONDS):
        parser.error(f'--shared-loop serves {", ".join(SHARED_PARTNERS)} (no --breakdown, no --baseline), with '
                     '0.01 <= --segment-s <= --seconds, 0 <= --segment-skip-ms < the segment and --seconds x the '
                     f'number of partners <= {SHARED_MAX_SECONDS:g} s (what the sim keeps of one run at 1 kHz)')
    if args.save_runs and args.breakdown:
        parser.error('--save-runs keeps the loop runs, not the --breakdown profiles')
    if args.dds_config and not args.dds_config.is_file():
        parser.error(f'--dds-config {args.dds_config}: no such file')
    if args.save_runs and not args.save_runs.resolve().parent.is_dir():
        parser.error(f'--save-runs {args.save_runs}: its folder does not exist')
    started = time.monotonic()
    hogs = start_hogs(args.load_hogs)
    if hogs:
        print(f'controlled load: {len(hogs)} busy-loop process(es) for the whole run')
    churn = start_churn() if args.load_churn else None
    if churn is not None:
        print('controlled load: pytest of ' + ' '.join(CHURN_TESTS) + ', again and again, for the whole run')
    try:
        return run_bench(args, modes, partners, transports, started)
    finally:
        for proc in LOOP_CHILDREN:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        stop_churn(churn)
        stop_hogs(hogs)


def interval_decision(lo: float, hi: float, goal: float) -> str:
    """What a bootstrap interval of a ratio says about ``ratio <= goal``."""
    if np.isnan(lo) or np.isnan(hi):
        return 'undecided: no misses in either column'
    if hi <= goal:
        return f'met: the whole interval [{lo:.2f}, {hi:.2f}] is <= {goal}'
    if lo > goal:
        return f'missed: the whole interval [{lo:.2f}, {hi:.2f}] is > {goal}'
    return f'undecided at this length: the interval [{lo:.2f}, {hi:.2f}] spans {goal}'


def decision_lines(servo: tuple, control: Optional[tuple], label: str) -> list:
    """The missed-cycles goal read from the bootstrap intervals of :func:`uncertainty_lines`: servo over
    the floor, and the echo against itself (``control``, None without echo2: while its interval reaches
    past [1/goal, goal], the run is too short to tell a servo that misses 1.5x as often from the echo)."""
    lines = [f'    servo/{label} missed cycles, from the interval: {interval_decision(*servo, GOAL_RATIO_MISSED)}']
    if control is not None:
        lo, hi = control
        if np.isnan(lo):
            verdict = 'no misses in either echo column'
        elif 1.0 / GOAL_RATIO_MISSED <= lo and hi <= GOAL_RATIO_MISSED:
            verdict = f'[{lo:.2f}, {hi:.2f}], inside [{1 / GOAL_RATIO_MISSED:.2f}, {GOAL_RATIO_MISSED}]: long enough'
        else:
            verdict = (f'[{lo:.2f}, {hi:.2f}], not inside [{1 / GOAL_RATIO_MISSED:.2f}, {GOAL_RATIO_MISSED}]: '
                       'too short to tell a 1.5x difference')
        lines.append(f'    the echo against itself (echo2/echo) for comparison: {verdict}')
    return lines


#: us of host steal time per cycle (all CPUs) above which a run counts as disturbed from outside (--max-steal-us):
#: 0.5 % of one CPU; /proc/stat counts in 10 ms ticks, 0.33 us per cycle of a 30 s run
MAX_STEAL_US = 5.0


def undisturbed_rounds(columns: list, limit_us: float) -> Optional[tuple]:
    """(kept, left_out) of the rounds of ``columns`` (one list of runs per column, round k at index k):
    kept are the round indices in which every run's host steal time per cycle was <= ``limit_us``;
    left_out names the others with their most stolen run. Steal is CPU time that the hypervisor gave
    to other guests: a disturbance from outside the machine that falls on one run and not on its
    partners of the round, so the whole round goes. None: the runs have no steal figures."""
    rounds = min(len(c) for c in columns)
    steal = [[float(c[k].get('steal_us', float('nan'))) for c in columns] for k in range(rounds)]
    if not any(np.isfinite(v) for row in steal for v in row):
        return None
    kept, left_out = [], []
    for k, row in enumerate(steal):
        if all(np.isfinite(v) and v <= limit_us for v in row):
            kept.append(k)
        else:
            left_out.append((k, max(v if np.isfinite(v) else float('inf') for v in row)))
    return kept, left_out


def undisturbed_lines(a: list, floor: list, columns: list, limit_us: float, label: str) -> list:
    """The servo/floor ratios again over the rounds that :func:`undisturbed_rounds` keeps."""
    found = undisturbed_rounds(columns, limit_us)
    if found is None:
        return ['    (no host steal figures in these runs: rounds not sorted by disturbance)']
    kept, left_out = found
    named = ', '.join(f'{k + 1} ({worst:.1f} us)' if np.isfinite(worst) else f'{k + 1} (no figure)'
                      for k, worst in left_out) or 'none'
    lines = [f'    rounds whose every run had host steal <= {limit_us:g} us per cycle (--max-steal-us): '
             f'{len(kept)} of {len(kept) + len(left_out)}; left out: {named}']
    if len(kept) < 2:
        return lines + ['    (fewer than 2 such rounds: no ratio over them)']
    a_kept, f_kept = [a[k] for k in kept], [floor[k] for k in kept]
    missed = safe_ratio(missed_fraction(a_kept), missed_fraction(f_kept))
    p99 = safe_ratio(pooled_p99(a_kept), pooled_p99(f_kept))
    lo, hi = bootstrap_interval(a_kept, f_kept, missed_fraction)
    lines.append(f'    over those rounds: servo/{label} missed {missed:.2f}, p99 {p99:.2f}; missed cycles, from the '
                 f'interval: {interval_decision(lo, hi, GOAL_RATIO_MISSED)}')
    return lines


def run_bench(args: argparse.Namespace, modes: list, partners: list, transports: list, started: float) -> int:
    """The interleaved runs, then the tables of :func:`report` (and ``--save-runs``)."""
    # each round starts the partners one place further on (echo servo echo2, servo echo2 echo, ...): a
    # fixed order gave one place a bias under process churn (echo2/echo 2.30x, 8 rounds x 10 s)
    def rotated(r: int) -> list:
        return partners[r % len(partners):] + partners[:r % len(partners)]
    # --shared-loop: one run per round, mode and transport serves every partner; else one run per partner
    order = [(mode, served, tr) for r in range(args.rounds) for mode in modes
             for served in ([rotated(r)] if args.shared_loop else [[p] for p in rotated(r)]) for tr in transports]
    runs: dict = {}
    notes: set = set()
    for i, (mode, served, tr) in enumerate(order):
        progress = f'[{i + 1}/{len(order)}]'
        with SoftirqPriority() if mode == 'rt_softirq' else contextlib.nullcontext() as softirq:
            measured = run_shared_loop(served, mode, tr, args, progress) if args.shared_loop \
                else {served[0]: run_loop(served[0], mode, tr, args, progress)}
        if softirq is not None and softirq.note:
            notes.add(softirq.note)
        for partner, raw in measured.items():
            notes |= raw.pop('notes')
            runs.setdefault((mode, partner, tr), []).append(raw)
    load = (f'{args.load_hogs} busy loops (--load-hogs)' if args.load_hogs else '') + \
        (' + ' if args.load_hogs and args.load_churn else '') + ('pytest churn (--load-churn)' if args.load_churn else '')
    load = load or 'no load of the bench\'s own'
    load += f', load average {os.getloadavg()[0]:.2f} at the end'
    if args.save_runs and not args.breakdown:
        save_runs(args.save_runs, runs, {'seconds': args.seconds, 'algorithm': args.algorithm, 'load': load,
                                         'shared_loop': args.segment_s if args.shared_loop else None,
                                         'echo_busy_us': args.echo_busy_us,
                                         'baseline': str(args.baseline) if args.baseline else None})
        print(f'runs saved: {args.save_runs} (print again, or pool with other saved runs: --from-runs FILE [FILE ...])')
    if args.breakdown:
        if notes:
            print('NOT APPLIED: ' + '; '.join(sorted(notes)))
        for mode in modes:
            for tr in transports:
                for partner in partners:
                    which = f'the servo of {args.baseline} (baseline)' if partner == 'profiled_baseline' else \
                        'this checkout\'s servo'
                    print_breakdown(runs[(mode, partner, tr)], f'{mode}, {tr}; {which}')
        hogs = f', {args.load_hogs} of them from --load-hogs' if args.load_hogs else ''
        print(f'(load average now: {os.getloadavg()[0]:.2f}{hogs} on {os.cpu_count()} cores; {time.monotonic() - started:.0f} s)')
        return 0
    return report(args, runs, modes, partners, transports, notes, started)


def report(args: argparse.Namespace, runs: dict, modes: list, partners: list, transports: list, notes: set,
           started: float) -> int:
    """The tables, the acceptance block and the plot of runs (measured now or ``--from-runs``)."""
    rounds = min(len(v) for v in runs.values())
    results = {key: pooled(r) for key, r in runs.items()}
    print()
    print(f'closed loop + torque_arm_sim, 1 kHz, K-1607, over {" and ".join(transports)} (ros = rclpy + '
          f'rmw_cyclonedds_cpp); servo = cartesian_stiffness_servo '
          f'({args.algorithm}), echo = bench/loop_echo_node.py (answers at once, no control law: the floor of '
          f'this machine + 2 DDS hops + Python message handling); {rounds} interleaved runs x '
          f'{args.seconds:.0f} s per column' + (f' (--shared-loop: each round one sim serving every column in turn, '
                                                f'{args.segment_s:g} s segments)' if args.shared_loop else ''))
    if notes:
        print('NOT APPLIED: ' + '; '.join(sorted(notes)))
    rows = [('command latency p50 (ms)', 'p50', None, '{:.3f}'), ('command latency p99 (ms)', 'p99', GOAL_P99_MS, '{:.3f}'),
            ('command latency max (ms)', 'max', None, '{:.2f}'),
            ('missed cycles (%)', 'missed', GOAL_MISSED_PERCENT, '{:.3f}'),
            ('  per run (%)', 'per_run', None, '{}'),
            ('  answers later than 1 ms (%)', 'late_answers', None, '{:.3f}'),
            ('  states never answered (%)', 'never', None, '{:.3f}'),
            ('  stalls (misses < 1.5 ms apart)', 'stalls', None, '{}'),
            ('  misses in the longest stalls', 'longest', None, '{}'),
            ('process CPU per cycle (us)', 'cpu_us', None, '{:.1f}'),
            ('  of it the main thread (us)', 'main_cpu_us', None, '{:.1f}'),
            ('sim process CPU per cycle (us)', 'sim_cpu_us', None, '{:.1f}'),
            ('process thread wake-ups per cycle', 'wakeups', None, '{:.2f}'),
            ('sim thread wake-ups per cycle', 'sim_wakeups', None, '{:.2f}'),
            ('UDP receive-buffer drops (system)', 'udp_drops', None, '{:.0f}'),
            ('ksoftirqd runs per 1000 cycles', 'ksoftirqd_runs', None, '{:.1f}'),
            ('ksoftirqd CPU per cycle (us)', 'ksoftirqd_us', None, '{:.2f}'),
            ('host steal time per cycle, all CPUs (us)', 'steal_us', None, '{:.2f}'),
            ('stale steps, old definition (%)', 'stale', None, '{:.3f}'),
            ('sim ticks > 0.5 ms late (%)', 'late_ticks', None, '{:.3f}'),
            ('sim timer overruns (> 20 steps)', 'overruns', None, '{}'),
            ('sim cycles measured', 'cycles', None, '{}')]
    columns = [(p, t) for p in partners for t in transports]
    for mode in modes:
        print()
        print(f'scheduling {mode}: {MODE_TITLES[mode]}')
        ratios = [('servo/goal', ('servo', transports[0]), None)] if 'servo' in partners else []
        if 'servo' in partners and 'echo' in partners:
            ratios += [(f'servo/echo {t}', ('servo', t), ('echo', t)) for t in transports]
        if 'echo2' in partners and 'echo' in partners:
            ratios += [(f'echo2/echo {t}', ('echo2', t), ('echo', t)) for t in transports]
        if 'echo_busy' in partners and 'echo' in partners:
            ratios += [(f'busy/echo {t}', ('echo_busy', t), ('echo', t)) for t in transports]
        if 'ros' in transports and 'dds' in transports:
            ratios += [(f'{p} ros/dds', (p, 'ros'), (p, 'dds')) for p in partners]
        print(f'{"figure":34s} ' + ' '.join(f'{p + " " + t:>11s}' for p, t in columns) + f' {"goal":>7s} '
              + ' '.join(f'{title:>14s}' for title, _, _ in ratios))
        for title, key, goal, fmt in rows:
            cells = [fmt.format(results[(mode, p, t)][key]) for p, t in columns]
            rcells = []
            for rtitle, num, den in ratios:
                a = results[(mode, *num)][key]
                b = goal if den is None else results[(mode, *den)][key]
                ok = key != 'per_run' and isinstance(a, (int, float)) and isinstance(b, (int, float)) and b \
                    and (den is not None or goal)
                rcells.append(f'{a / b:.2f}' if ok else '')
            print(f'{title:34s} ' + ' '.join(f'{c:>11s}' for c in cells) + f' {("< " + str(goal)) if goal else "":>7s} '
                  + ' '.join(f'{c:>14s}' for c in rcells))
    if 'servo' in partners and 'echo' in partners:
        print()
        both = 'echo2' in partners
        label = 'floor' if both else 'echo'
        print('acceptance (issue 13), servo/' + label + ' measured side by side in this run' +
              (' (the floor: the echo columns echo and echo2 pooled, the same program run twice in every round):'
               if both else ':'))
        goals = (('missed cycles', 'missed', GOAL_RATIO_MISSED), ('p99 latency', 'p99', GOAL_RATIO_P99),
                 ('CPU time per cycle', 'cpu_us', GOAL_RATIO_CPU))
        for mode in modes:
            for tr in transports:
                e, s_ = results[(mode, 'echo', tr)], results[(mode, 'servo', tr)]
                a = runs[(mode, 'servo', tr)]
                floor = [[x, y] for x, y in zip(runs[(mode, 'echo', tr)], runs[(mode, 'echo2', tr)])] if both \
                    else runs[(mode, 'echo', tr)]
                f = pooled(flat_runs(floor)) if both else e
                for title, key, goal in goals:
                    ratio = s_[key] / f[key] if f[key] else float('inf') if s_[key] else 0.0
                    print(f'  {mode} {tr} {title}: servo {s_[key]:.3f} / {label} {f[key]:.3f} = {ratio:.2f} '
                          f'(goal <= {goal}) {"yes" if ratio <= goal else "NO"}')
                if both:
                    e2 = results[(mode, 'echo2', tr)]
                    print('    against one echo column alone (servo/echo, servo/echo2): ' + '; '.join(
                        f'{title} {safe_ratio(s_[key], e[key]):.2f}, {safe_ratio(s_[key], e2[key]):.2f}'
                        for title, key, _ in goals))
                if rounds > 1:
                    print('    (not the acceptance statistic: how far the pooled ratios above move with the rounds)')
                    lines, servo_interval = uncertainty_lines(a, floor, f'servo/{label}')
                    control = None
                    if both:
                        lines.append(f'    control: the echo against itself (echo2/echo, the noise floor of these '
                                     f'ratios): missed {safe_ratio(e2["missed"], e["missed"]):.2f}, p99 '
                                     f'{safe_ratio(e2["p99"], e["p99"]):.2f}')
                        control_lines, control = uncertainty_lines(runs[(mode, 'echo2', tr)], runs[(mode, 'echo', tr)],
                                                                   'echo2/echo')
                        lines += control_lines
                    for line in lines + decision_lines(servo_interval, control, label):
                        print(line)
                    for line in undisturbed_lines(a, floor, [runs[(mode, p, tr)] for p in partners],
                                                  args.max_steal_us, label):
                        print(line)
                if 'echo_busy' in partners:
                    b = results[(mode, 'echo_busy', tr)]
                    print(f'    control: echo_busy (the echo + {busy_label(args.echo_busy_us)}, CPU per cycle '
                          f'{b["cpu_us"]:.1f} us against the servo\'s {s_["cpu_us"]:.1f}) over the {label}: missed '
                          f'{safe_ratio(b["missed"], f["missed"]):.2f}, p99 {safe_ratio(b["p99"], f["p99"]):.2f}')
                    if rounds > 1:
                        for line in uncertainty_lines(runs[(mode, 'echo_busy', tr)], floor, f'echo_busy/{label}')[0]:
                            print(line)
                base = results.get((mode, 'baseline', tr))
                if base is not None:
                    print(f'  {mode} {tr} baseline servo ({args.baseline}): missed {base["missed"]:.3f} % '
                          f'({base["missed"] / e["missed"] if e["missed"] else float("inf"):.2f}x echo), p99 '
                          f'{base["p99"]:.3f} ms ({base["p99"] / e["p99"]:.2f}x), CPU {base["cpu_us"]:.1f} us '
                          f'({base["cpu_us"] / e["cpu_us"]:.2f}x)')
    hogs = f', {args.load_hogs} of them from --load-hogs' if args.load_hogs else ''
    load = 'printed from saved runs' if args.from_runs else \
        f'load average now: {os.getloadavg()[0]:.2f}{hogs} on {os.cpu_count()} cores'
    print(f'(servo/goal < 1 meets the goal (servo on {transports[0]}); servo/echo compares the servo with the floor '
          f'measured in the same session; ros/dds is the rclpy figure over the dds one. {load}; '
          f'{time.monotonic() - started:.0f} s)')
    plot(results, args.plot, args.algorithm)
    print(f'plot: {args.plot}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
