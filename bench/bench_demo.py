"""Benchmark of the circle-drawing graph: demo wall time and the bridge's achieved rate.

    PYTHONPATH=. /work/venv/bin/python bench/bench_demo.py

    PYTHONPATH=. /work/venv/bin/python bench/bench_demo.py --runs 3 --viz-only   # part 0 only

0. Markers and TF: ``vsa-cubebot demo --no-animations`` (the simulator publishing /tf,
   drawing_markers running, /tf and the markers recorded) against ``--no-viz`` (neither),
   alternated ``--runs`` times (default 3) in this one run: every run's wall and CPU time, the
   ratio of the mean wall times vs the 1.10 goal, and the ratio of the CPU times.
1. ``vsa-cubebot demo`` (default settings, one GIF per trial, into a temporary folder): wall time
   vs the 60 s goal, and per trial the achieved real-time factor of the lockstep graph (sim s /
   wall s); then ``render`` of its 4 s optimal trial at 20 frames/s vs the 15 s goal.
2. The graph launched in real time (``vsa-cubebot launch circle_drawing``, realtime simulator):
   rate of ``/vsa_cubes/command`` and of ``/vsa_cube_sim/measurements`` over 8 s of wall time,
   measured by a probe node, vs the bridge's 200 Hz.
"""

import argparse
import json
import os
import random
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


CPU = {}


def _demo(env, out, *extra):
    """Wall time (s) of one ``vsa-cubebot demo --out OUT EXTRA`` and its report (None on failure);
    the CPU time (s) of the demo and every process it waited for goes to ``CPU[out]``."""
    t0, c0 = time.monotonic(), _children_cpu()
    r = subprocess.run([sys.executable, '-m', 'vsa_cubebot_control.cli', 'demo', '--out', out, *extra],
                       env=env, capture_output=True, text=True, timeout=600)
    wall = time.monotonic() - t0
    CPU[out] = _children_cpu() - c0
    if r.returncode != 0:
        print(r.stderr[-3000:])
        return None, None
    return wall, json.loads((Path(out) / 'report.json').read_text())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--runs', type=int, default=3, help='alternated runs of each setting in part 0 (>= 1)')
    ap.add_argument('--viz-only', action='store_true', help='part 0 only')
    args = ap.parse_args(argv)
    if args.runs < 1:
        print(f'bench_demo: --runs {args.runs}: give at least 1', file=sys.stderr)
        return 2
    runs = args.runs
    env = dict(os.environ)
    env['PYTHONPATH'] = str(REPO) + os.pathsep + env.get('PYTHONPATH', '')
    domain = random.SystemRandom().randint(101, 200)
    env['ROS_DOMAIN_ID'] = str(domain)
    with tempfile.TemporaryDirectory() as tmp:
        # 0. markers + TF: the demo with state_publisher + drawing_markers (no GIFs) and without
        #    them (--no-viz), alternated, side by side in this one run
        walls = {'viz': [], 'no_viz': []}
        cpus = {'viz': [], 'no_viz': []}
        loads = [os.getloadavg()[0]]
        for k, (key, extra) in enumerate([('no_viz', ('--no-viz',)), ('viz', ('--no-animations',))] * runs):
            print(f'  [{k + 1}/{2 * runs}] demo {" ".join(extra)} ...', file=sys.stderr, flush=True)
            out_k = str(Path(tmp) / f'{key}{k}')
            wall_k, _ = _demo(env, out_k, *extra)
            if wall_k is None:
                return 1
            walls[key].append(wall_k)
            cpus[key].append(CPU[out_k])
            loads.append(os.getloadavg()[0])
        print(f'== markers and TF (vsa_cube_sim publish_tf + drawing_markers, recorded), {runs} alternated runs each'
              f' (1-min load average {min(loads):.2f} .. {max(loads):.2f} before / between / after the runs)')
        for key in ('no_viz', 'viz'):
            print(f'demo {key:7s} wall  ' + ', '.join(f'{w:6.1f}' for w in walls[key])
                  + f' s   mean {sum(walls[key]) / runs:6.1f} s')
        ratio = sum(walls['viz']) / sum(walls['no_viz'])
        print(f'with / without markers+TF  ratio {ratio:5.3f}   goal <= 1.10   (of the mean wall times; run by run '
              + ', '.join(f'{v / n:5.3f}' for v, n in zip(walls['viz'], walls['no_viz'])) + ')')
        for key in ('no_viz', 'viz'):
            print(f'demo {key:7s} CPU   ' + ', '.join(f'{c:6.1f}' for c in cpus[key])
                  + f' s   (all its processes, user + system)')
        print(f'CPU with / without         ratio {sum(cpus["viz"]) / sum(cpus["no_viz"]):5.3f}   '
              '(the wall ratio on a machine with idle cores is at most this)')
        if args.viz_only:
            return 0
        # 1. what `make demo` runs (with one GIF per trial)
        print('  [demo with animations] ...', file=sys.stderr, flush=True)
        wall, report = _demo(env, str(Path(tmp) / 'full'))
        if wall is None:
            return 1
        from vsa_cubebot_control.viz.render import render
        t0, c0 = time.perf_counter(), time.process_time()
        res = render(Path(tmp) / 'full' / 'optimal.mcap', Path(tmp) / 'optimal_bench.gif', fps=20.0)
        render_s, render_cpu = time.perf_counter() - t0, time.process_time() - c0
        print('== vsa-cubebot render of a 4 s trial at 20 frames/s (in process, incl. importing matplotlib)')
        print(f'render {res.frames} frames        {render_s:6.1f} s   goal < 15 s     ratio goal/measured '
              f'{15.0 / render_s:5.2f}   (CPU {render_cpu:.1f} s, load average {os.getloadavg()[0]:.2f})')
    print('== demo (vsa-cubebot demo, defaults: with one GIF per trial)')
    print(f'demo wall time            {wall:6.1f} s   goal < 60 s   ratio goal/measured {60.0 / wall:5.2f}'
          f'   (CPU {CPU[str(Path(tmp) / "full")]:.1f} s)')
    print(f'  (report.json wall_s     {report["wall_s"]:6.1f} s, without interpreter start)')
    for t in report['trial_details']:
        print(f'  trial {t["name"]:8s} sim {t["sim_s"]:4.1f} s in {t["wall_s"]:5.2f} s wall: graph real-time factor '
              f'{t["achieved_real_time_factor"]:5.2f} (lockstep, 200 Hz of sim time; '
              f'+{t["startup_wall_s"]:.1f} s to start sim and bridge)')

    os.environ['ROS_DOMAIN_ID'] = str(domain)
    from vsa_cubebot_control.transport import QoS, create_transport
    from vsa_cubebot_control.transport.messages import JointState, JointTrajectory
    proc = subprocess.Popen([sys.executable, '-m', 'vsa_cubebot_control.cli', 'launch', 'circle_drawing',
                             '--quiet'], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stdout:
            if 'nodes ready' in line:
                break
        probe = create_transport('bench_probe', backend='dds')
        stamps = {'cmd': [], 'meas': []}
        probe.create_subscription(JointTrajectory, '/vsa_cubes/command',
                                  lambda m: stamps['cmd'].append(time.monotonic()), QoS.COMMAND)
        probe.create_subscription(JointState, '/vsa_cube_sim/measurements',
                                  lambda m: stamps['meas'].append(time.monotonic()), QoS.STREAM)
        probe.spin_until(lambda: len(stamps['cmd']) > 10, 30)
        stamps['cmd'].clear()
        stamps['meas'].clear()
        start = time.monotonic()
        probe.spin_until(lambda: False, 8.0)
        span = time.monotonic() - start
        probe.shutdown()
    finally:
        proc.send_signal(2)
        proc.communicate(timeout=30)
    cmd_rate = len(stamps['cmd']) / span
    meas_rate = len(stamps['meas']) / span
    print('== graph in real time (vsa-cubebot launch circle_drawing, realtime simulator)')
    print(f'bridge command rate       {cmd_rate:6.1f} Hz  target 200 Hz   ratio {cmd_rate / 200.0:5.2f}')
    print(f'simulator measurement rate{meas_rate:6.1f} Hz  target 200 Hz   ratio {meas_rate / 200.0:5.2f}')
    print(f'(machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
