"""Seed 000's three drawing trials and the reference-height sweep, run through the cores directly.

Pipeline per trial (no middleware): circle design of the arm branch
(:func:`.circle_design.design_circle`: IK + optimal joint stiffness) -> per-trial joint stiffness
(I: every joint at the upper bound, II: every joint at the lower bound, III: the optimiser's
result; ``III-paper``: the paper's reported pattern, joints 1 and 3 at the minimum, 2 and 4 at the
maximum) -> presets from the datasheet lookup of each module (vsa branch) -> equilibrium
references, shifted by :func:`..vsa.gravity_compensation.gravity_compensated_equilibrium` when
gravity compensation is on -> module servos + quasi-static arm simulation (:mod:`..sim`) at the
simulation rate, references interpolated along the periodic plan -> metrics of
:mod:`..metrics.drawing` (the one definition shared with the bag analysis).

API: :func:`load_setup` -> :class:`DrawingSetup`; :func:`run_trial` -> :class:`TrialRun`;
:func:`run_paper_trials`, :func:`reference_sweep`, :func:`gravity_sag_effect`,
:func:`records` (the runs as :class:`.paper_report.TrialRecord`: claims and figures are in
:mod:`.paper_report`), :func:`run_offline` (everything, for the docs).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from ..arm.gravity import gravity_torque
from ..config_files import load_parameters, share_file
from ..errors import InputError
from ..sim.vsa_arm import PlaneFrame, VsaArmSim
from ..sim.surface import sphere_support
from ..sim.world import CONFIG_FILE, NODE_NAME, WorldConfig, build_sim, make_surface, world_config_from_parameters
from ..vsa.gravity_compensation import gravity_compensated_equilibrium
from ..vsa.module_config import load_vsa_config
from .circle_design import CircleDesign, design_circle
from ..design_setup import load_design_config, load_drawing_model
from ..stiffness.trajectory import drawing_error_joint_stiffness
from ..metrics.drawing import DrawingMetrics, drawing_metrics
from ..output_files import atomic_write_text
from .paper_report import (DRAWING_ERROR, PAPER_PATTERN, TRIAL_LABELS, TRIALS, TrialRecord, paper_claims,
                           write_figures)

PathLike = Union[str, Path]
Progress = Optional[Callable[[str], None]]

@dataclass(frozen=True)
class DrawingSetup:
    """Everything a trial needs: the plan (design), the modules, the simulated world, the plane."""

    design: CircleDesign
    chain: Any
    modules: Tuple[Any, ...]          # vsa ModuleSpec per joint (params, lookup)
    world: WorldConfig
    plane: PlaneFrame
    links: Any                        # LinkInertia of the arm (arm config's arm.links.*)
    period: float                     # s
    laps: int = 2

    @property
    def params(self) -> List[Any]:
        return [m.params for m in self.modules]


def load_setup(sim_config: Optional[PathLike] = None, arm_config: Optional[PathLike] = None,
               vsa_config: Optional[PathLike] = None, laps: int = 2) -> DrawingSetup:
    """Read the three configuration files (defaults: the installed ones) and plan the circle."""
    if not isinstance(laps, int) or laps < 1:
        raise InputError('laps', laps, 'an integer >= 1')
    sim_path = Path(sim_config) if sim_config is not None else share_file(CONFIG_FILE)
    world = world_config_from_parameters(load_parameters(sim_path, NODE_NAME), str(sim_path), sim_path.parent)
    cfg = load_design_config(arm_config, vsa_config)
    design = design_circle(cfg)
    vsa = load_vsa_config(vsa_config)
    modules = vsa.joint_modules()
    if len(modules) != cfg.chain.n:
        raise InputError('vsa_cube.joint_module_ids', len(modules), f'{cfg.chain.n} modules, one per joint')
    plane = PlaneFrame.from_circle(cfg.task)
    return DrawingSetup(design=design, chain=cfg.chain, modules=tuple(modules), world=world, plane=plane,
                        links=cfg.links, period=float(cfg.task.period), laps=laps)


def trial_stiffness(setup: DrawingSetup, name: str) -> np.ndarray:
    """Joint stiffness (Nm/rad), (N, n) along the plan, of trial ``name`` (see :data:`TRIAL_LABELS`)."""
    trial = {t.key: t for t in TRIALS + (PAPER_PATTERN, DRAWING_ERROR)}.get(name)
    if trial is None:
        raise InputError('trial', name, f'one of {sorted(TRIAL_LABELS)}')
    d = setup.design
    lo, hi = d.bounds.lower, d.bounds.upper
    N = d.q.shape[0]
    if trial.stiffness == 'max':
        return np.tile(hi, (N, 1))
    if trial.stiffness == 'min':
        return np.tile(lo, (N, 1))
    if trial.stiffness == 'paper':
        pattern = np.where(np.arange(lo.size) % 2 == 0, lo, hi)
        return np.tile(pattern, (N, 1))
    if trial.stiffness == 'drawing_error':
        m = load_drawing_model()
        return drawing_error_joint_stiffness(setup.chain, d.q, setup.plane.normal, d.bounds, m.loads, m.pen_radius,
                                             m.links, m.gravity, m.spring_a).stiffness
    return np.array(d.stiffness, dtype=float)


def trial_references(setup: DrawingSetup, stiffness: np.ndarray, gravity_compensation: bool,
                     load_aware: bool = False) -> Tuple[np.ndarray, np.ndarray]:
    """Equilibrium (rad) and preset (rad) references along the plan, (N, n) each.

    ``load_aware``: pick each preset so that the stiffness *under the gravity load* is the
    requested one (the vsa lookup's ``preset_under_load``; clamped where the load alone stiffens
    the module beyond it) instead of the datasheet stiffness at zero load.
    """
    q = setup.design.q
    g = gravity_torque(setup.chain, setup.links, q, setup.world.sim.gravity)
    if load_aware:
        presets = np.column_stack([np.asarray(m.lookup.preset_under_load(stiffness[:, j], -g[:, j]).preset,
                                              dtype=float) for j, m in enumerate(setup.modules)])
    else:
        presets = np.column_stack([np.asarray(m.lookup.preset(stiffness[:, j]).preset, dtype=float)
                                   for j, m in enumerate(setup.modules)])
    if not gravity_compensation:
        return q.copy(), presets
    return gravity_compensated_equilibrium(setup.params, q, presets, g), presets


def _periodic(samples: np.ndarray, period: float, t: np.ndarray) -> np.ndarray:
    """Linear interpolation of plan samples (N, n) at times ``t`` (s), periodic."""
    N = samples.shape[0]
    x = (np.asarray(t) % period) / period * N
    i0 = np.floor(x).astype(int) % N
    i1 = (i0 + 1) % N
    w = (x - np.floor(x))[:, None]
    return samples[i0] * (1.0 - w) + samples[i1] * w


@dataclass
class TrialRun:
    """One simulated trial: time series (SI) and its metrics."""

    name: str
    label: str
    reference_height: float           # m
    gravity_compensation: bool
    times: np.ndarray                 # (T,) s
    tips: np.ndarray                  # (T, 3) m, pen tip (tool point), base frame
    contact_points: np.ndarray        # (T, 3) m
    in_contact: np.ndarray            # (T,) bool
    forces: np.ndarray                # (T, 3) N, force of the surface on the pen
    normal_force: np.ndarray          # (T,) N
    clearance: np.ndarray             # (T,) m, sphere clearance (>= 0: no penetration)
    q: np.ndarray                     # (T, n) rad
    converged: np.ndarray             # (T,) bool
    iterations: np.ndarray            # (T,) int
    metrics: DrawingMetrics
    wall_time: float                  # s
    extra: Dict[str, Any] = field(default_factory=dict)

    @property
    def sim_time(self) -> float:
        return float(self.times[-1]) if self.times.size else 0.0

    def record(self, path_points: np.ndarray) -> TrialRecord:
        """The report's view of this run (:mod:`.paper_report`); ``path_points`` the desired circle (m)."""
        m = self.metrics
        return TrialRecord(trial=self.name, name=self.name, label=self.label, mse_mm2=m.mse_mm2,
                           contact_share=m.contact_share, peak_force_n=m.peak_force_n,
                           mean_force_n=m.mean_force_n, reference_height_mm=self.reference_height * 1e3,
                           times=self.times, tips=self.tips, path_points=np.asarray(path_points, dtype=float))

    def summary(self) -> Dict[str, Any]:
        """JSON-ready summary (metrics + run facts)."""
        out = {'name': self.name, 'label': self.label, 'reference_height_mm': self.reference_height * 1e3,
               'gravity_compensation': self.gravity_compensation}
        out.update(self.metrics.report_fields())
        out.update({'rms_error_mm': self.metrics.rms_error_mm, 'max_error_mm': self.metrics.max_error_mm,
                    'min_clearance_mm': float(self.clearance.min() * 1e3),
                    'unconverged_steps': int(np.count_nonzero(~self.converged)),
                    'mean_iterations': float(self.iterations.mean()),
                    'sim_time_s': self.sim_time, 'wall_time_s': self.wall_time,
                    'real_time_factor': self.sim_time / self.wall_time if self.wall_time > 0 else float('inf')})
        out.update(self.extra)
        return out


def run_trial(setup: DrawingSetup, name: str, reference_height: Optional[float] = None,
              gravity_compensation: Optional[bool] = None, laps: Optional[int] = None,
              stiffness: Optional[np.ndarray] = None, sim: Optional[VsaArmSim] = None,
              duration: Optional[float] = None, load_aware: bool = False) -> TrialRun:
    """Simulate trial ``name`` for ``laps`` circles (or ``duration`` s) at ``reference_height`` (m; default: config)."""
    ref = setup.world.reference_height if reference_height is None else float(reference_height)
    comp = setup.world.gravity_compensation if gravity_compensation is None else bool(gravity_compensation)
    laps = setup.laps if laps is None else laps
    K = trial_stiffness(setup, name) if stiffness is None else np.asarray(stiffness, dtype=float)
    eq_plan, preset_plan = trial_references(setup, K, comp, load_aware)
    if sim is None:
        sim = build_sim(setup.world, setup.chain, setup.links, setup.params, setup.plane, ref)
    dt = sim.dt
    steps = int(round((laps * setup.period if duration is None else duration) / dt))
    if steps < 1:
        raise InputError('duration', duration, f'at least one step ({dt} s)')
    t = np.arange(1, steps + 1) * dt
    eq_t = _periodic(eq_plan, setup.period, t)
    pr_t = _periodic(preset_plan, setup.period, t)
    n = setup.chain.n
    tips = np.empty((steps, 3))
    cpts = np.empty((steps, 3))
    contact = np.empty(steps, dtype=bool)
    forces = np.empty((steps, 3))
    fn = np.empty(steps)
    clr = np.empty(steps)
    qs = np.empty((steps, n))
    ok = np.empty(steps, dtype=bool)
    its = np.empty(steps, dtype=int)
    start = time.perf_counter()
    sim.reset(eq_plan[0], preset_plan[0], q_guess=setup.design.q[0])
    for k in range(steps):
        sim.set_references(eq_t[k], pr_t[k])
        s = sim.step(dt)
        tips[k] = s.pen_tip
        cpts[k] = s.contact_point
        contact[k] = s.in_contact
        forces[k] = s.contact_force
        fn[k] = s.normal_force
        clr[k] = s.clearance
        qs[k] = s.q
        ok[k] = s.converged
        its[k] = s.iterations
    wall = time.perf_counter() - start
    metrics = drawing_metrics(t, tips, setup.design.positions, setup.plane.normal, contact_times=t,
                              in_contact=contact, force_times=t, contact_forces=forces)
    extra = {}
    per_lap = int(round(setup.period / dt))
    if duration is None and laps >= 2 and per_lap * laps == steps:
        # "within each trial the trajectory is repeated almost exactly at every cycle" (sec. VI)
        lap_tips = tips.reshape(laps, per_lap, 3)
        extra['lap_repeatability_mm'] = float(np.sqrt(np.mean(np.sum((lap_tips[1:] - lap_tips[:-1]) ** 2, axis=2))) * 1e3)
    if load_aware:
        extra['load_aware_presets'] = True
    return TrialRun(name=name, label=TRIAL_LABELS.get(name, name), reference_height=ref,
                    gravity_compensation=comp, times=t, tips=tips, contact_points=cpts, in_contact=contact,
                    forces=forces, normal_force=fn, clearance=clr, q=qs, converged=ok, iterations=its,
                    metrics=metrics, wall_time=wall, extra=extra)


def run_paper_trials(setup: DrawingSetup, reference_height: Optional[float] = None,
                     gravity_compensation: Optional[bool] = None, names: Sequence[str] = ('I', 'II', 'III'),
                     progress: Progress = None) -> List[TrialRun]:
    """Trials ``names`` at the same reference height (default: the configured one)."""
    out = []
    for name in names:
        run = run_trial(setup, name, reference_height, gravity_compensation)
        out.append(run)
        if progress:
            m = run.metrics
            progress(f'trial {name:9s} ref {run.reference_height * 1e3:+6.2f} mm  gc={run.gravity_compensation!s:5s} '
                     f'MSE {m.mse_mm2:7.2f} mm^2  contact {100 * m.contact_share:5.1f} %  '
                     f'peak {m.peak_force_n:5.2f} N  mean {m.mean_force_n:5.2f} N  ({run.wall_time:.1f} s)')
    return out


def experimenter_reference_height(setup: DrawingSetup, name: str = 'III', gravity_compensation: Optional[bool] = None,
                                  preload: float = 0.00165) -> float:
    """Reference height (m) the experimenters would choose for trial ``name``: lower the pen until the
    (compliant) arm touches in every trough along the circle, then ``preload`` (m) more.

    Computed from one lap of the free arm (no surface): for each sample of the tip-sphere centre
    ``c`` (plane coordinates ``x, y, z``), the surface at offset ``o`` is touched where
    ``z <= o + h_r(x, y)`` (``h_r`` the tip-sphere offset of the un-shifted surface); touching
    everywhere needs ``o >= max(z - h_r)``, i.e. reference height ``-max(z - h_r)``, minus ``preload``.
    Without gravity compensation the sagging arm's path is lower, so the reference comes out higher.
    """
    comp = setup.world.gravity_compensation if gravity_compensation is None else bool(gravity_compensation)
    sim = build_sim(setup.world, setup.chain, setup.links, setup.params, setup.plane)
    surface0 = make_surface(setup.world.surface, 0.0)
    sim.surface = None
    K = trial_stiffness(setup, name)
    eq_plan, preset_plan = trial_references(setup, K, comp)
    steps = int(round(setup.period / sim.dt))
    t = np.arange(1, steps + 1) * sim.dt
    eq_t = _periodic(eq_plan, setup.period, t)
    pr_t = _periodic(preset_plan, setup.period, t)
    sim.reset(eq_plan[0], preset_plan[0], q_guess=setup.design.q[0])
    worst = -np.inf
    r = setup.world.sim.pen_radius
    start = None
    for k in range(steps):
        sim.set_references(eq_t[k], pr_t[k])
        st = sim.step()
        x, y, z = setup.plane.to_plane(st.sphere_centre)
        sup = sphere_support(surface0, r, float(x), float(y), start)
        start = sup.contact[:2]
        worst = max(worst, float(z - sup.height))
    return -worst - float(preload)


#: Reference heights (m) of the default trial I sweep: from above the peaks to below the troughs.
DEFAULT_SWEEP = tuple(h * 1e-3 for h in (6.0, 4.0, 2.0, 0.0, -2.0, -4.0, -5.85, -7.5, -10.0, -12.0))


def reference_sweep(setup: DrawingSetup, heights: Sequence[float] = DEFAULT_SWEEP, name: str = 'I',
                    laps: int = 1, gravity_compensation: Optional[bool] = None,
                    progress: Progress = None) -> List[TrialRun]:
    """Trial ``name`` at each reference height (m): the paper's "skims when high, pushes when lowered"."""
    out = []
    for h in heights:
        run = run_trial(setup, name, h, gravity_compensation, laps=laps)
        out.append(run)
        if progress:
            m = run.metrics
            progress(f'sweep {name} ref {h * 1e3:+6.2f} mm  contact {100 * m.contact_share:5.1f} %  '
                     f'peak {m.peak_force_n:5.2f} N  MSE {m.mse_mm2:7.2f} mm^2')
    return out


def gravity_sag_effect(setup: DrawingSetup, names: Sequence[str] = ('I', 'II', 'III')) -> List[Dict[str, float]]:
    """Free arm (no surface) at the first plan point: pen displacement (mm) with and without compensation."""
    out = []
    p0 = setup.design.positions[0]
    n = setup.plane.normal
    for name in names:
        K = trial_stiffness(setup, name)
        row: Dict[str, float] = {'trial': name}
        for comp in (False, True):
            eq, pr = trial_references(setup, K, comp)
            sim = build_sim(setup.world, setup.chain, setup.links, setup.params, setup.plane, surface=None)
            sim.surface = None
            s = sim.reset(eq[0], pr[0], q_guess=setup.design.q[0])
            d = s.pen_tip - p0
            key = 'compensated' if comp else 'uncompensated'
            row[f'{key}_normal_mm'] = float(d @ n * 1e3)
            row[f'{key}_in_plane_mm'] = float(np.linalg.norm(d - (d @ n) * n) * 1e3)
            row[f'{key}_joint_sag_rad'] = float(np.max(np.abs(s.q - setup.design.q[0])))
        out.append(row)
    return out


def records(setup: DrawingSetup, runs: Sequence[TrialRun]) -> List[TrialRecord]:
    """The report's records (:mod:`.paper_report`) of ``runs`` against the planned circle."""
    return [run.record(setup.design.positions) for run in runs]


def _markdown_table(title: str, header: Sequence[str], rows: Sequence[Sequence[str]]) -> List[str]:
    """A bold title, a markdown table of ``rows`` (cells already formatted) and a blank line;
    nothing without rows."""
    if not rows:
        return []
    return [f'**{title}**', '', '| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header),
            *('| ' + ' | '.join(row) + ' |' for row in rows), '']


def format_tables(result: Dict[str, Any]) -> str:
    """Markdown tables of a :func:`run_offline` result (trials, sweep, sag, claims)."""
    def trial_row(r):
        rep = r.get('lap_repeatability_mm')
        return (r['name'], f"{r['reference_height_mm']:+.2f}", f"{r['mse_mm2']:.2f}", f"{100 * r['contact_share']:.1f}",
                f"{r['peak_force_n']:.2f}", f"{r['mean_force_n']:.2f}", f"{r['max_error_mm']:.2f}",
                '-' if rep is None else f'{rep:.3f}', f"{r['min_clearance_mm'] * 1e3:.1f}")

    trial_header = ('trial', 'ref (mm)', 'MSE (mm^2)', 'contact (%)', 'peak N (N)', 'mean N (N)', 'max err (mm)',
                    'lap repeat (mm)', 'min clearance (um)')
    lines = _markdown_table('Trials with gravity compensation, same reference height', trial_header,
                            [trial_row(r) for r in result.get('trials', [])])
    lines += _markdown_table('Trials without gravity compensation, reference set for the sagging compliant arm',
                             trial_header, [trial_row(r) for r in result.get('trials_without_gravity_compensation', [])])
    lines += _markdown_table('Trial I reference-height sweep',
                             ('ref (mm)', 'contact (%)', 'peak N (N)', 'mean N (N)', 'MSE (mm^2)'),
                             [(f"{r['reference_height_mm']:+.2f}", f"{100 * r['contact_share']:.1f}",
                               f"{r['peak_force_n']:.2f}", f"{r['mean_force_n']:.2f}", f"{r['mse_mm2']:.2f}")
                              for r in result.get('sweep_trial_I', [])])
    lines += _markdown_table('Free arm at the first circle point: pen displacement from the plan',
                             ('trial presets', 'without: normal (mm)', 'without: in-plane (mm)',
                              'without: max joint sag (rad)', 'with: normal (mm)', 'with: in-plane (mm)'),
                             [(r['trial'], f"{r['uncompensated_normal_mm']:+.2f}", f"{r['uncompensated_in_plane_mm']:.2f}",
                               f"{r['uncompensated_joint_sag_rad']:.3f}", f"{r['compensated_normal_mm']:+.1e}",
                               f"{r['compensated_in_plane_mm']:.1e}") for r in result.get('gravity_sag', [])])
    for key, title in (('claims', 'Paper claims, with compensation'),
                       ('claims_without_gravity_compensation', 'Paper claims, without compensation')):
        if result.get(key):
            lines.append(f'**{title}**')
            lines.append('')
            for c in result[key]:
                lines.append(f"- [{'x' if c['holds'] else ' '}] {c['claim']}: {c['detail']}")
            lines.append('')
    return '\n'.join(lines)


def run_offline(outdir: Optional[PathLike] = None, setup: Optional[DrawingSetup] = None,
                sweep_heights: Sequence[float] = DEFAULT_SWEEP, with_uncompensated: bool = True,
                progress: Progress = None) -> Dict[str, Any]:
    """Everything for the demo / docs: trials I, II, III (+ III-paper), without gravity compensation
    too (optional), the trial I sweep, the gravity sag table, the paper's claims; PNGs and
    ``drawing_trials.json`` into ``outdir`` when given. Returns the JSON-ready result."""
    t0 = time.perf_counter()
    setup = setup or load_setup()
    trials = run_paper_trials(setup, names=('I', 'II', 'III', 'III-paper'), progress=progress)
    main = [t for t in trials if t.name in ('I', 'II', 'III')]
    uncomp = []
    ref_uncomp = None
    if with_uncompensated:
        # Without compensation the experimenters would set the height for the sagging compliant arm.
        ref_uncomp = experimenter_reference_height(setup, 'III', gravity_compensation=False)
        uncomp = run_paper_trials(setup, reference_height=ref_uncomp, gravity_compensation=False,
                                  names=('I', 'II', 'III'), progress=progress)
    sweep = reference_sweep(setup, sweep_heights, progress=progress) if sweep_heights else []
    sag = gravity_sag_effect(setup)
    result = {
        'reference_height_mm': setup.world.reference_height * 1e3,
        'experimenter_reference_height_mm': experimenter_reference_height(setup) * 1e3,
        'reference_height_without_gravity_compensation_mm': None if ref_uncomp is None else ref_uncomp * 1e3,
        'trials': [t.summary() for t in trials],
        'trials_without_gravity_compensation': [t.summary() for t in uncomp],
        'sweep_trial_I': [r.summary() for r in sweep],
        'gravity_sag': sag,
        'claims': paper_claims(records(setup, main), records(setup, sweep)),
        'claims_without_gravity_compensation': paper_claims(records(setup, uncomp)) if uncomp else [],
    }
    if outdir is not None:
        paths = write_figures(records(setup, main), records(setup, sweep), outdir)
        if uncomp:
            paths += write_figures(records(setup, uncomp), [], outdir, suffix='_without_gravity_compensation')
        result['figures'] = [str(p) for p in paths]
        out = atomic_write_text(Path(outdir) / 'drawing_trials.json', json.dumps(result, indent=2))
        result['json'] = str(out)
    result['wall_time_s'] = time.perf_counter() - t0
    return result


__all__ = ['TRIAL_LABELS', 'DEFAULT_SWEEP', 'DrawingSetup', 'TrialRun', 'load_setup', 'trial_stiffness',
           'trial_references', 'experimenter_reference_height', 'run_trial', 'run_paper_trials', 'reference_sweep', 'gravity_sag_effect',
           'records', 'format_tables', 'run_offline']
