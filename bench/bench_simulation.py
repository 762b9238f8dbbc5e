"""Benchmark of the drawing-world simulator (one run, ratios side by side).

    PYTHONPATH=. /work/venv/bin/python bench/bench_simulation.py [--seconds S]

Figures: real-time factor of the simulator alone (simulated time / elapsed time at the configured
rate, goal >= 10), free arm (no surface) and drawing in contact on the wavy surface (trial III),
both by wall clock and by this process's CPU time (the machine is shared: CPU time is what the
simulator would get on an idle core); wall time of the three offline trials at one lap each
(goal: well inside the 60 s of the whole demo, here <= 20 s for the simulator's share).
"""

import argparse
import os
import time
from dataclasses import replace

import numpy as np

from vsa_cubebot_control.experiments.drawing_trials import load_setup, run_paper_trials, trial_references, trial_stiffness
from vsa_cubebot_control.sim.world import build_sim

RTF_GOAL = 10.0
TRIALS_GOAL_S = 20.0


def simulate(setup, seconds, with_surface, rate=None):
    K = trial_stiffness(setup, 'III')
    eq, preset = trial_references(setup, K, True)
    world = setup.world if rate is None else replace(setup.world, sim=replace(setup.world.sim, rate_hz=rate))
    sim = build_sim(world, setup.chain, setup.links, setup.params, setup.plane)
    if not with_surface:
        sim.surface = None
    N = eq.shape[0]
    steps = int(round(seconds / sim.dt))
    sim.reset(eq[0], preset[0], q_guess=setup.design.q[0])
    refs = []
    for k in range(steps):
        x = ((k + 1) * sim.dt % setup.period) / setup.period * N
        i = int(x) % N
        w = x - int(x)
        refs.append((eq[i] * (1 - w) + eq[(i + 1) % N] * w, preset[i] * (1 - w) + preset[(i + 1) % N] * w))
    contact = 0
    its = 0
    w0, c0 = time.perf_counter(), time.process_time()
    for e, p in refs:
        sim.set_references(e, p)
        s = sim.step()
        contact += s.in_contact
        its += s.iterations
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    return steps, sim.dt, wall, cpu, contact / steps, its / steps


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=10.0, help='simulated seconds per case (one circle = 10 s)')
    args = ap.parse_args()
    setup = load_setup(laps=1)
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else float('nan')
    print(f'== bench_simulation: rate {setup.world.sim.rate_hz:g} Hz, {args.seconds:g} s simulated per case, '
          f'numpy {np.__version__}, load average {load:.2f} on {os.cpu_count()} cores', flush=True)
    print(f'{"case":42s} {"steps/s":>9s} {"RTF wall":>9s} {"RTF cpu":>8s} {"goal":>5s} {"ratio(cpu)":>10s} '
          f'{"contact":>8s} {"iter/step":>9s}')
    rate = setup.world.sim.rate_hz
    for label, surf, r in ((f'free arm (no surface), {rate:g} Hz', False, None),
                           (f'trial III on the wavy surface, {rate:g} Hz', True, None),
                           ('trial III on the wavy surface, 500 Hz', True, 500.0)):
        steps, dt, wall, cpu, share, its = simulate(setup, args.seconds if r is None else args.seconds / 2, surf, r)
        rtf_w, rtf_c = steps * dt / wall, steps * dt / cpu
        print(f'{label:42s} {steps / wall:9.0f} {rtf_w:9.1f} {rtf_c:8.1f} {RTF_GOAL:5.0f} {rtf_c / RTF_GOAL:10.2f} '
              f'{100 * share:7.1f}% {its:9.2f}', flush=True)
    w0, c0 = time.perf_counter(), time.process_time()
    runs = run_paper_trials(setup)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    sim_s = sum(r.sim_time for r in runs)
    print(f'three offline trials (1 lap each, {sim_s:g} s simulated): wall {wall:.1f} s, cpu {cpu:.1f} s, '
          f'goal <= {TRIALS_GOAL_S:g} s, ratio goal/wall {TRIALS_GOAL_S / wall:.2f}')
    for r in runs:
        m = r.metrics
        print(f'  trial {r.name:4s} MSE {m.mse_mm2:7.2f} mm^2  contact {100 * m.contact_share:5.1f} %  '
              f'peak {m.peak_force_n:5.2f} N  mean {m.mean_force_n:5.2f} N')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
