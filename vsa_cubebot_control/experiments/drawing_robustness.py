"""Honest evaluation of the stiffness designs on surfaces the planner was not tuned on (issue 18).

Designs (joint stiffness along the plan): I all at the maximum, II all at the minimum, III the
sec(beta) optimum of seed 000 eq. (20), ``III-paper`` the paper's two-level pattern (joints 1, 3
min; 2, 4 max), IV the minimum of the expected drawing error
(:mod:`..stiffness.drawing_error`, statistics of the *nominal* wavy surface). Each runs through the
same simulator (:func:`.drawing_trials.run_trial`: presets, gravity compensation, quasi-static arm
with contact and friction) on

* ``wavy``: the paper's surface (W_h 11.7 mm, W_s 28.6 mm) at 8 placements (orientation and
  phase spread over the pattern's period);
* ``finer`` / ``coarser``: spacing 20 mm (height 5.7 mm: the nominal trough radius) / 40 mm
  (height 11.7 mm), 4 placements each, height maps the planner never saw (its model keeps the
  nominal statistics).

Reported per design: mean and worst MSE (mm^2) and the lowest contact share over the surfaces,
per family and overall; a repeat of one run measures the run-to-run spread (the simulator is
deterministic, so it is 0 unless something is not), and the standard error of the mean over
placements is the statistical spread for "within the spread" comparisons. :func:`model_breakdown`
splits the model's expected error into coupling, slope and friction parts (the explanation of why
the paper's pattern does well).

API: :func:`evaluation_surfaces`, :func:`design_stiffness`, :func:`run_robustness`,
:func:`model_breakdown`, :func:`goal_checks`, :func:`format_robustness`, :func:`write_robustness_figure`.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence

import numpy as np

from ..design_setup import DrawingModel, load_drawing_model
from ..errors import InputError
from ..sim.surface import WavySurface
from ..sim.world import build_sim
from ..stiffness.drawing_error import DrawingLoads, drawing_error
from ..output_files import atomic_write_text
from ..plotting import pyplot, save_figure
from ..stiffness.conservative import geometric_stiffness
from ..stiffness.trajectory import drawing_error_joint_stiffness, drawing_geometry_along, mean_contact_force
from .drawing_trials import DrawingSetup, load_setup, run_trial, trial_stiffness

Progress = Optional[Callable[[str], None]]

DESIGNS = ('I', 'II', 'III', 'III-paper', 'IV')
DESIGN_LABELS = {
    'I': 'I: all joints at maximum stiffness',
    'II': 'II: all joints at minimum stiffness',
    'III': 'III: sec(beta) optimum (eq. 20)',
    'III-paper': "paper's two-level pattern (1, 3 min; 2, 4 max)",
    'IV': 'IV: drawing-error optimum',
}


@dataclass(frozen=True)
class EvalSurface:
    """One evaluation surface: ``family`` ('wavy', 'finer', 'coarser'), seed 000 sinusoid
    parameters (m, rad, (m, m))."""

    family: str
    label: str
    waviness_height: float
    waviness_spacing: float
    angle: float
    phase: tuple

    def height_map(self, reference_height: float) -> WavySurface:
        """The surface placed for the commanded tip ``reference_height`` (m) above its mean plane."""
        return WavySurface(self.waviness_height, self.waviness_spacing, -float(reference_height), self.angle,
                           self.phase)


def evaluation_surfaces(height: float = 0.0117, spacing: float = 0.0286, placements: int = 8,
                        finer_spacing: float = 0.020, coarser_spacing: float = 0.040,
                        other_placements: int = 4) -> List[EvalSurface]:
    """The surfaces of the evaluation: ``placements`` of the nominal wavy surface and
    ``other_placements`` each of a finer and a coarser one. The finer one keeps the nominal trough
    radius W_s^2 / (pi^2 W_h) = 7.1 mm (height scaled by (W_s / 28.6 mm)^2: 5.7 mm at 20 mm), so the
    6 mm felt tip still reaches every trough bottom as on the paper's surface (a narrower trough
    wedges the tip between two flanks, outside what the quasi-static simulator resolves); the
    coarser one keeps the height (11.7 mm at 40 mm spacing). Placement k: orientation
    k * 90 deg / count (the pattern repeats every 90 deg) and phase (frac(0.618 k), frac(0.382 k +
    0.5)) of the spacing (a low-discrepancy spread over the period)."""
    if not isinstance(placements, int) or placements < 1 or not isinstance(other_placements, int) \
            or other_placements < 0:
        raise InputError('placements', (placements, other_placements), 'integers >= 1 and >= 0')
    out = []
    for family, ws, count in (('wavy', spacing, placements), ('finer', finer_spacing, other_placements),
                              ('coarser', coarser_spacing, other_placements)):
        wh = height * min(1.0, (ws / spacing) ** 2)
        for k in range(count):
            angle = 0.5 * math.pi * k / count
            phase = ((0.618034 * k) % 1.0 * ws, (0.381966 * k + 0.5) % 1.0 * ws)
            out.append(EvalSurface(family, f'{family} {wh * 1e3:.1f}/{ws * 1e3:.1f} mm, {math.degrees(angle):.1f} deg, '
                                           f'phase ({phase[0] * 1e3:.1f}, {phase[1] * 1e3:.1f}) mm',
                                   wh, ws, angle, phase))
    return out


def design_stiffness(setup: DrawingSetup, name: str, model: Optional[DrawingModel] = None) -> np.ndarray:
    """Joint stiffness (N, n) Nm/rad of design ``name`` along the plan (IV: the drawing-error optimum,
    with ``model``'s statistics when given, else the installed configs')."""
    if name != 'IV' or model is None:
        return trial_stiffness(setup, name)
    d = setup.design
    plan = drawing_error_joint_stiffness(setup.chain, d.q, setup.plane.normal, d.bounds, model.loads,
                                         model.pen_radius, model.links, model.gravity, model.spring_a)
    return plan.stiffness


def model_breakdown(setup: DrawingSetup, stiffness: Dict[str, np.ndarray], model: DrawingModel) -> List[Dict[str, Any]]:
    """The model's expected error (mm^2, mean over the plan) per design, built up term by term:
    coupling only (flat surface, no friction: F_n = h / c_nn moves the pen through E^T C n), + slope,
    + friction (the full model); and the same without the gravity terms."""
    d = setup.design
    geo = drawing_geometry_along(setup.chain, d.q, setup.plane.normal, model.pen_radius, model.links,
                                 model.gravity, model.spring_a)
    geo0 = drawing_geometry_along(setup.chain, d.q, setup.plane.normal, model.pen_radius)
    L = model.loads
    variants = {'coupling': replace(L, slope_std=0.0, friction=0.0, quadrature=1),
                'coupling+slope': replace(L, friction=0.0),
                'full': L}
    rows = []
    for name, x in stiffness.items():
        row: Dict[str, Any] = {'design': name}
        for key, loads in variants.items():
            row[key] = float(np.mean(drawing_error(x, geo, loads)) * 1e6)
        row['full_without_gravity_terms'] = float(np.mean(drawing_error(x, geo0, L)) * 1e6)
        rows.append(row)
    return rows


def conservative_effect(setup: DrawingSetup, stiffness: Dict[str, np.ndarray], model: DrawingModel,
                        iterations: int = 6) -> Dict[str, Any]:
    """What footnote 1's geometric stiffness changes under the same loads: per design, the model's
    expected error (mm^2) without and with -K_g(F) of the design's own mean contact force F
    (fixed point over ``iterations``), the largest |F| (N); and how far IV's optimum moves."""
    d = setup.design
    geo = drawing_geometry_along(setup.chain, d.q, setup.plane.normal, model.pen_radius, model.links,
                                 model.gravity, model.spring_a)
    H = setup.chain.position_jacobian_derivative(d.q)
    rows = []
    for name, x in stiffness.items():
        force = np.zeros((geo.N, 3))
        for _ in range(iterations):
            g_it = replace(geo, gravity_stiffness=geo.gravity_stiffness - geometric_stiffness(H, force))
            force = mean_contact_force(x, g_it, model.loads)
        g_it = replace(geo, gravity_stiffness=geo.gravity_stiffness - geometric_stiffness(H, force))
        plain = float(np.mean(drawing_error(x, geo, model.loads)) * 1e6)
        cct = float(np.mean(drawing_error(x, g_it, model.loads)) * 1e6)
        rows.append({'design': name, 'plain_mm2': plain, 'conservative_mm2': cct,
                     'relative_change': cct / plain - 1, 'max_force_n': float(np.linalg.norm(force, axis=1).max())})
    args = (setup.chain, d.q, setup.plane.normal, d.bounds, model.loads, model.pen_radius, model.links,
            model.gravity, model.spring_a)
    p0 = drawing_error_joint_stiffness(*args)
    p1 = drawing_error_joint_stiffness(*args, conservative=True)
    return {'designs': rows, 'iv_max_stiffness_change_nm_per_rad': float(np.abs(p1.stiffness - p0.stiffness).max()),
            'iv_expected_error_plain_mm2': float(p0.expected_error.mean() * 1e6),
            'iv_expected_error_conservative_mm2': float(p1.expected_error.mean() * 1e6),
            'iv_fixed_point_iterations': p1.iterations}


def _summary(values: Sequence[float]) -> Dict[str, float]:
    v = np.asarray(values, dtype=float)
    return {'mean': float(v.mean()), 'worst': float(v.max()), 'best': float(v.min()),
            'sem': float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else 0.0, 'count': int(v.size)}


_WORKER_SETUP: Optional[DrawingSetup] = None


def _worker_init(laps: int, period: float) -> None:
    global _WORKER_SETUP
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # the parent handles Ctrl-C
    _WORKER_SETUP = replace(load_setup(laps=laps), period=period)


def _worker_run(surface: EvalSurface, name: str, stiffness: np.ndarray, laps: int) -> Dict[str, Any]:
    return _simulate(_WORKER_SETUP, surface, name, stiffness, laps)


def _simulate(setup: DrawingSetup, surface: EvalSurface, name: str, stiffness: np.ndarray, laps: int) -> Dict[str, Any]:
    """One design on one surface: metrics (or the reason the simulator stopped)."""
    sim = build_sim(setup.world, setup.chain, setup.links, setup.params, setup.plane,
                    surface=surface.height_map(setup.world.reference_height))
    try:
        run = run_trial(setup, name, stiffness=stiffness, sim=sim, laps=laps)
    except InputError as exc:   # the simulator could not continue (e.g. the tip wedged): a result too
        return {'failed': str(exc)}
    m = run.metrics
    return {'mse_mm2': m.mse_mm2, 'contact_share': m.contact_share, 'peak_force_n': m.peak_force_n,
            'mean_force_n': m.mean_force_n, 'unconverged_steps': int(np.count_nonzero(~run.converged)),
            'wall_time_s': run.wall_time}


def run_robustness(setup: Optional[DrawingSetup] = None, surfaces: Optional[Sequence[EvalSurface]] = None,
                   designs: Sequence[str] = DESIGNS, laps: int = 1, model: Optional[DrawingModel] = None,
                   repeat_check: bool = True, progress: Progress = None, jobs: int = 1) -> Dict[str, Any]:
    """Every design on every surface through the simulator; JSON-ready result (see module docstring).
    ``jobs`` > 1 runs the simulations in that many spawned processes (same results: deterministic)."""
    t0 = time.perf_counter()
    setup = setup or load_setup(laps=laps)
    model = model or load_drawing_model()
    surfaces = list(surfaces) if surfaces is not None else evaluation_surfaces()
    unknown = [d for d in designs if d not in DESIGN_LABELS]
    if unknown:
        raise InputError('designs', unknown, f'names among {list(DESIGNS)}')
    ref = setup.world.reference_height
    K = {name: design_stiffness(setup, name, model) for name in designs}
    runs: List[Dict[str, Any]] = []
    done = 0
    # a design whose stiffness equals an earlier one's exactly gets that run's result: the simulator is
    # deterministic (the repeat check below measures it), so simulating it again only costs time
    same_as = {}
    for i, name in enumerate(designs):
        twin = next((o for o in designs[:i] if o not in same_as and np.array_equal(K[o], K[name])), None)
        if twin is not None:
            same_as[name] = twin
    tasks = [(si, name) for si in range(len(surfaces)) for name in designs if name not in same_as]
    results: Dict[tuple, Dict[str, Any]] = {}

    def report(si: int, name: str, row: Dict[str, Any]) -> None:
        nonlocal done
        results[(si, name)] = row
        done += 1
        if progress:
            label = surfaces[si].label
            if 'failed' in row:
                progress(f'[{done:3d}/{len(tasks)}] {label:52s} {name:9s} FAILED: {row["failed"]}')
            else:
                progress(f'[{done:3d}/{len(tasks)}] {label:52s} {name:9s} MSE {row["mse_mm2"]:6.2f} mm^2  '
                         f'contact {100 * row["contact_share"]:5.1f} %  peak {row["peak_force_n"]:4.2f} N  '
                         f'({row["wall_time_s"]:.1f} s)')
    if jobs > 1 and len(tasks) > 1:
        import multiprocessing   # stdlib
        ctx = multiprocessing.get_context('spawn')
        with ctx.Pool(min(jobs, len(tasks)), initializer=_worker_init, initargs=(setup.laps, setup.period)) as pool:
            pending = {pool.apply_async(_worker_run, (surfaces[si], name, K[name], laps)): (si, name)
                       for si, name in tasks}
            for fut, (si, name) in pending.items():
                report(si, name, fut.get())
    else:
        for si, name in tasks:
            report(si, name, _simulate(setup, surfaces[si], name, K[name], laps))
    for si, surf in enumerate(surfaces):
        for name in designs:
            row = results[(si, same_as.get(name, name))]
            runs.append(dict(row, design=name, surface=si, family=surf.family,
                             **({'same_stiffness_as': same_as[name]} if name in same_as else {})))
    repeat = None
    if repeat_check and surfaces:
        name = 'IV' if 'IV' in designs else designs[0]
        name = same_as.get(name, name)
        again = _simulate(setup, surfaces[0], name, K[name], laps).get('mse_mm2', math.nan)
        first = next(r.get('mse_mm2', math.nan) for r in runs if r['design'] == name and r['surface'] == 0)
        repeat = {'design': name, 'surface': 0, 'first_mse_mm2': first, 'second_mse_mm2': again,
                  'abs_difference_mm2': abs(again - first)}
        if progress:
            progress(f'repeat run ({name}, surface 0): {first:.6f} vs {again:.6f} mm^2')
    families = ['all'] + sorted({s.family for s in surfaces}, key=['wavy', 'finer', 'coarser'].index)
    table = {}
    for name in designs:
        mine = [r for r in runs if r['design'] == name]
        table[name] = {}
        for fam in families:
            every = [r for r in mine if fam == 'all' or r['family'] == fam]
            sel = [r for r in every if 'failed' not in r]
            if not sel:
                table[name][fam] = {'mean': math.nan, 'worst': math.inf, 'best': math.nan, 'sem': math.nan,
                                    'count': 0, 'failed': len(every), 'min_contact': 0.0, 'max_peak_force_n': math.nan}
                continue
            table[name][fam] = dict(_summary([r['mse_mm2'] for r in sel]), failed=len(every) - len(sel),
                                    min_contact=float(min(r['contact_share'] for r in sel)),
                                    max_peak_force_n=float(max(r['peak_force_n'] for r in sel)))
    result = {'reference_height_mm': ref * 1e3, 'laps': laps, 'period_s': setup.period,
              'same_stiffness': same_as,
              'designs': {n: DESIGN_LABELS[n] for n in designs},
              'stiffness_range': {n: {'min': K[n].min(axis=0).tolist(), 'max': K[n].max(axis=0).tolist()}
                                  for n in designs},
              'planner_loads': {'height_mean_mm': model.loads.height_mean * 1e3,
                                'height_std_mm': model.loads.height_std * 1e3,
                                'slope_std': model.loads.slope_std, 'friction': model.loads.friction,
                                'mass_error_std': model.loads.mass_error_std},
              'surfaces': [{'family': s.family, 'label': s.label, 'waviness_spacing_mm': s.waviness_spacing * 1e3,
                            'angle_deg': math.degrees(s.angle), 'phase_mm': [p * 1e3 for p in s.phase]}
                           for s in surfaces],
              'runs': runs, 'table': table, 'repeat': repeat,
              'model_breakdown': model_breakdown(setup, K, model),
              'conservative': conservative_effect(setup, K, model)}
    result['goals'] = goal_checks(result)
    result['wall_time_s'] = time.perf_counter() - t0
    return result


def goal_checks(result: Dict[str, Any]) -> List[Dict[str, Any]]:
    """Issue 18's goals on a :func:`run_robustness` result: IV mean <= 0.7 x III, IV mean no worse than
    the paper's pattern within the spread, IV worst no worse than either, IV contact >= 95 %."""
    t = result['table']
    if not {'III', 'III-paper', 'IV'} <= set(t):
        return []
    IV, III, P = t['IV']['all'], t['III']['all'], t['III-paper']['all']
    rep = result.get('repeat') or {}
    spread = max(IV['sem'], P['sem'], rep.get('abs_difference_mm2', 0.0))
    return [
        {'goal': 'IV mean MSE <= 0.7 x III mean', 'holds': IV['mean'] <= 0.7 * III['mean'],
         'detail': f"{IV['mean']:.3f} vs 0.7 x {III['mean']:.3f} = {0.7 * III['mean']:.3f} mm^2 "
                   f"(ratio {IV['mean'] / III['mean']:.3f})"},
        {'goal': "IV mean MSE no worse than the paper's pattern (within the spread)",
         'holds': IV['mean'] <= P['mean'] + spread,
         'detail': f"{IV['mean']:.3f} vs {P['mean']:.3f} mm^2, spread (largest s.e.m. / repeat difference) "
                   f"{spread:.3f} mm^2"},
        {'goal': "IV worst MSE no worse than III's and the paper's pattern's worst",
         'holds': IV['worst'] <= min(III['worst'], P['worst']) + spread,
         'detail': f"worst IV {IV['worst']:.3f}, III {III['worst']:.3f}, paper {P['worst']:.3f} mm^2"},
        {'goal': 'IV keeps >= 95 % contact on every surface (and every run completes)',
         'holds': IV['min_contact'] >= 0.95 and IV.get('failed', 0) == 0,
         'detail': f"lowest contact {100 * IV['min_contact']:.1f} %, failed runs {IV.get('failed', 0)}"},
    ]


def format_robustness(result: Dict[str, Any]) -> str:
    """Markdown tables: mean / worst MSE per design and family, model breakdown, goals."""
    t = result['table']
    fams = list(next(iter(t.values())).keys())
    lines = ['| design | ' + ' | '.join(f'{f} mean / worst (mm^2)' for f in fams)
             + ' | lowest contact (%) | s.e.m. all (mm^2) | failed runs |',
             '|---|' + '---|' * (len(fams) + 3)]
    for name, row in t.items():
        lines.append(f'| {name} | ' + ' | '.join(f"{row[f]['mean']:.2f} / {row[f]['worst']:.2f}" for f in fams)
                     + f" | {100 * row['all']['min_contact']:.1f} | {row['all']['sem']:.2f} | {row['all'].get('failed', 0)} |")
    lines += ['', '| design | model: coupling only | + slope | + friction (full) | full, no gravity terms (mm^2) |',
              '|---|---|---|---|---|']
    for r in result['model_breakdown']:
        lines.append(f"| {r['design']} | {r['coupling']:.2f} | {r['coupling+slope']:.2f} | {r['full']:.2f} | "
                     f"{r['full_without_gravity_terms']:.2f} |")
    cc = result.get('conservative')
    if cc:
        lines += ['', '| design | model, plain (mm^2) | with footnote-1 K_g (mm^2) | change | largest mean contact force (N) |',
                  '|---|---|---|---|---|']
        for r in cc['designs']:
            lines.append(f"| {r['design']} | {r['plain_mm2']:.3f} | {r['conservative_mm2']:.3f} | "
                         f"{100 * r['relative_change']:+.2f} % | {r['max_force_n']:.2f} |")
        lines.append(f"\nIV with the conservative option: optimum moves by at most "
                     f"{cc['iv_max_stiffness_change_nm_per_rad']:.2e} Nm/rad ({cc['iv_fixed_point_iterations']} "
                     f"fixed-point iterations); expected error {cc['iv_expected_error_plain_mm2']:.3f} -> "
                     f"{cc['iv_expected_error_conservative_mm2']:.3f} mm^2.")
    rep = result.get('repeat')
    if rep:
        lines += ['', f"Run-to-run: design {rep['design']} on surface 0 twice: {rep['first_mse_mm2']:.6f} and "
                      f"{rep['second_mse_mm2']:.6f} mm^2 (difference {rep['abs_difference_mm2']:.2e})."]
    lines.append('')
    for g in result.get('goals', []):
        lines.append(f"- [{'x' if g['holds'] else ' '}] {g['goal']}: {g['detail']}")
    return '\n'.join(lines)


def write_robustness_figure(result: Dict[str, Any], path: Path) -> Path:
    """PNG: per design, the MSE on every surface (dots, by family), the mean (bar) and the worst (line)."""
    plt = pyplot()
    path = Path(path)
    names = list(result['table'])
    colours = {'wavy': 'tab:blue', 'finer': 'tab:orange', 'coarser': 'tab:green'}
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i, name in enumerate(names):
        row = result['table'][name]['all']
        ax.bar(i, row['mean'], color='0.85', edgecolor='0.4', width=0.6, label='mean' if i == 0 else None)
        ax.plot([i - 0.3, i + 0.3], [row['worst']] * 2, 'r-', lw=2, label='worst' if i == 0 else None)
        for j, fam in enumerate(colours):
            v = [r['mse_mm2'] for r in result['runs'] if r['design'] == name and r['family'] == fam
                 and 'failed' not in r]
            if v:
                ax.plot(np.full(len(v), i - 0.15 + 0.15 * j), v, 'o', ms=3.5, color=colours[fam],
                        label=fam if i == 0 else None)
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(names)
    ax.set_ylabel('MSE of the drawn circle (mm$^2$)')
    ax.set_title(f"Designs on {len(result['surfaces'])} surfaces the planner was not tuned on "
                 f"(reference {result['reference_height_mm']:+.1f} mm)", fontsize=10)
    ax.grid(axis='y', alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
    return path


def write_result(result: Dict[str, Any], outdir: Path) -> List[Path]:
    """``robustness.json`` and ``robustness.png`` into ``outdir`` (atomic)."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    js = outdir / 'robustness.json'
    atomic_write_text(js, json.dumps(result, indent=1))
    return [js, write_robustness_figure(result, outdir / 'robustness.png')]


__all__ = ['DESIGNS', 'DESIGN_LABELS', 'EvalSurface', 'evaluation_surfaces', 'design_stiffness', 'model_breakdown',
           'conservative_effect', 'run_robustness', 'goal_checks', 'format_robustness', 'write_robustness_figure', 'write_result']
