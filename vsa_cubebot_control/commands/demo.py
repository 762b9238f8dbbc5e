"""``vsa-cubebot demo`` (= ``make demo``): seed 000's three drawing trials through the whole node graph.

What runs (every node its own process but ``drawing_markers``, which runs in the demo's process
beside the recorder; all on one transport: ``--transport``, else ``$VSA_CUBEBOT_TRANSPORT``, else
``auto`` = rclpy where it imports, the embedded ``dds`` elsewhere; ``/robot_description`` and
``/tf`` come from ``vsa_cube_sim``'s ``publish_tf``, not from a ``state_publisher``):

1. ``trajectory_planner``, ``stiffness_optimizer`` and ``preset_lookup`` once (the plan is latched);
2. per trial, a fresh ``vsa_cube_sim`` (lockstep, publishing ``/clock``) and ``module_bridge``
   (``use_sim_time``; 200 Hz of sim time, trial I/II via ``fixed_stiffness_nm_per_rad``): the graph
   runs as fast as the simulator allows and simulated time stays exact; an in-process recorder
   (the bags branch's :class:`~vsa_cubebot_control.bags.recorder.Recorder`) writes
   ``<out>/<trial>.mcap``; the trial's numbers come from the bag through
   :func:`~vsa_cubebot_control.analysis.bag_analysis.analyze_bag` (the same code as ``vsa-cubebot analyze``);
3. in parallel, in a separate process, the reference-height sweep of trial I through the cores
   offline (:func:`~vsa_cubebot_control.experiments.drawing_trials.reference_sweep`), to stay
   within the time budget.

Writes ``<out>/report.json``, ``<out>/fig11_paths.png``, ``<out>/fig12_mse.png``,
``<out>/sweep_trial_I.png`` and one animation per trial, ``<out>/<trial>.gif`` (``vsa-cubebot
render`` of its bag: the arm from TF, surface, paths, stiffness ellipsoids); prints the table and whether the paper's claims hold in this run.
"""

import argparse

HELP = "run the paper's three trials through the node graph, record bags, report and plot"

def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--out', default='out/demo', metavar='DIR', help='output folder (default out/demo)')
    parser.add_argument('--period', type=float, default=4.0, metavar='S',
                        help='circle period for the demo (s of sim time; default 4, the config has 10: '
                             'the simulation is quasi-static, so the period mostly sets the run time)')
    parser.add_argument('--laps', type=float, default=1.0, help='circles per trial (default 1)')
    parser.add_argument('--reference-height', type=float, default=None, metavar='MM',
                        help='commanded pen tip above the surface mean plane, mm, -50..50 (default: config)')
    parser.add_argument('--sweep', default='4,0,-4,-7.5,-11', metavar='MM,...',
                        help="trial I reference heights for the sweep, mm, each -50..50 ('' = no sweep)")
    parser.add_argument('--no-gravity-compensation', action='store_true')
    parser.add_argument('--no-viz', action='store_true',
                        help='no /tf from the simulator, no drawing_markers (no markers) and no animations')
    parser.add_argument('--no-animations', action='store_true', help='record TF and markers but render no GIFs')
    parser.add_argument('--no-figures', action='store_true',
                        help='write no PNG figures (report.json, the bags and the table only)')
    parser.add_argument('--no-offline', action='store_true',
                        help="no offline runs through the cores: no gravity-sag table, no paper's two-level "
                             "pattern (nor the claim that compares with it), no sweep (needs --sweep '')")
    parser.add_argument('--animation-fps', type=float, default=20.0, metavar='F',
                        help='frames per second of sim time of the per-trial GIFs (default 20)')
    parser.add_argument('--domain-id', type=int, default=None,
                        help='ROS_DOMAIN_ID to join (default: an isolated one: a random domain in 101..200 with '
                             'no participant on it; $ROS_DOMAIN_ID is not joined). Whatever the domain, the '
                             'run fails (exit 2) if a process outside it publishes on its topics')
    parser.add_argument('--transport', choices=('ros', 'dds', 'auto'), default=None,
                        help='middleware of every node and of the recorder: ros (rclpy), dds (embedded Cyclone '
                             'DDS) or auto (default: $VSA_CUBEBOT_TRANSPORT, else auto)')
    parser.add_argument('--node-transport', action='append', default=[], metavar='NODE=ros|dds',
                        help='run this node on another transport than --transport (a mixed graph: checks that '
                             'rclpy and embedded-DDS nodes interoperate); repeatable')
    parser.add_argument('--trials', default='stiff,soft,optimal,drawing_error', metavar='NAME,...',
                        help='trials to run, of stiff (I), soft (II), optimal (III), drawing_error (IV, the '
                             "optimiser with objective drawing_error); default all four (the paper's claims are "
                             'checked only when I-III ran)')
    parser.add_argument('--verbose', action='store_true', help="echo the nodes' output")


def run(args: argparse.Namespace) -> int:
    from ..experiments.graph_demo import run_demo
    from ..nodes.drawing_markers import DrawingMarkers   # run in the demo's process (experiments/ import no nodes/)
    return run_demo(args, markers_node=DrawingMarkers)
