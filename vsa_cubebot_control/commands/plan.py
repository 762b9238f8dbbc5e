"""``vsa-cubebot plan``: the offline seed 000 design (circle IK + optimal joint stiffness)."""

import argparse
import json
import os
import sys

HELP = 'design the circle task offline: joint trajectory and optimal joint stiffness (seed 000)'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--config', metavar='FILE', help='arm/task parameter YAML '
                        '(default: the installed config/vsa_cubebot_arm.yaml)')
    parser.add_argument('--points', type=int, metavar='N', help='number of circle samples (>= 2)')
    parser.add_argument('--contact-force', type=float, metavar='NEWTON',
                        help='conservative congruence with this pen contact force (default: config, 0)')
    parser.add_argument('--friction', type=float, metavar='MU', help='friction coefficient with --contact-force')
    parser.add_argument('--objective', choices=('sec_beta', 'drawing_error'), default='sec_beta',
                        help="joint-stiffness objective: sec_beta (seed 000 eq. (20), default) or drawing_error "
                             "(expected squared in-plane pen deflection, doc/stiffness_design.md)")
    parser.add_argument('--world-config', metavar='FILE', help='drawing_error: the simulated world whose surface '
                        'statistics, masses, friction and pen it assumes (default: config/vsa_cube_sim.yaml)')
    parser.add_argument('--json', action='store_true', help='print the plan as JSON (SI units)')


def run(args: argparse.Namespace) -> int:
    from ..experiments.circle_design import design_circle, pattern_text, with_objective
    from ..design_setup import load_design_config, load_drawing_model

    cfg = load_design_config(args.config)
    design = design_circle(cfg, points=args.points, contact_force=args.contact_force, friction=args.friction)
    if args.objective != 'sec_beta':
        model = load_drawing_model(args.world_config, arm_config=args.config)
        design = with_objective(design, cfg.chain, args.objective, model)
    if args.json:
        text = json.dumps(design.plan(), indent=1, allow_nan=False)   # strict JSON, built before writing
        try:
            sys.stdout.write(text + '\n')
            sys.stdout.flush()
        except BrokenPipeError:   # the reader stopped early (plan --json | head): not an error
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    print(f'{len(design.t)} points, max position residual {design.residuals.max():.2e} m, '
          f'sigma_min {design.sigma_min:.4g} N/m, contact force {design.contact_force:g} N')
    print(f'objective {args.objective}; bounds over the trajectory: ' + pattern_text(design))
    if args.objective == 'drawing_error':
        print(f"expected drawing error {design.extra['expected_error_mm2']:.3f} mm^2 (mean over the points), "
              f"KKT residual {design.extra['kkt_residual']:.1e}")
    print('(use --json for the full plan)')
    return 0
