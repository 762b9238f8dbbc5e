"""The demo's bags show the arm: URDF, TF, markers; `vsa-cubebot render` draws them (slow, one short demo)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from vsa_cubebot_control.bags import extract
from vsa_cubebot_control.bags.reader import BagReader
from vsa_cubebot_control.transport import messages as m
from vsa_cubebot_control.viz.bag_scene import read_scene
from vsa_cubebot_control.rotations import matrix_from_wxyz
from proc_util import fresh_domain

pytestmark = [pytest.mark.integration, pytest.mark.slow]
PERIOD = 2.0
FPS = 10.0


@pytest.fixture(scope='module')
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp('vizdemo') / 'out'
    env = dict(os.environ, ROS_DOMAIN_ID=str(fresh_domain()), PYTHONUNBUFFERED='1')
    r = subprocess.run([sys.executable, '-m', 'vsa_cubebot_control.cli', 'demo', '--out', str(out), '--period',
                        str(PERIOD), '--sweep', '', '--animation-fps', str(FPS)],
                       capture_output=True, text=True, env=env, timeout=400)
    assert r.returncode == 0, r.stderr[-3000:]
    return out, json.loads((out / 'report.json').read_text())


def _bag(out, name='optimal'):
    return out / f'{name}.mcap'


def _all(reader, topic):
    return [x.data for x in reader.messages(topics=[topic])]


def test_bags_hold_description_tf_and_markers_with_their_qos(demo):
    out, _ = demo
    topics = BagReader(_bag(out)).topics()
    expect = {'/robot_description': ('std_msgs/msg/String', 'transient_local'),
              '/tf_static': ('tf2_msgs/msg/TFMessage', 'transient_local'),
              '/tf': ('tf2_msgs/msg/TFMessage', 'volatile'),
              '/drawing_markers/scene': ('visualization_msgs/msg/MarkerArray', 'transient_local'),
              '/drawing_markers/live': ('visualization_msgs/msg/MarkerArray', 'volatile'),
              '/drawing_markers/tracking_error': ('geometry_msgs/msg/Vector3Stamped', 'volatile')}
    for topic, (kind, durability) in expect.items():
        info = topics[topic]
        assert info.ros_type == kind
        assert {q.durability for q in info.qos} == {durability} and {q.reliability for q in info.qos} == {'reliable'}
    urdf = m.deserialize(m.String, _all(BagReader(_bag(out)), '/robot_description')[-1]).data
    assert urdf.startswith('<?xml') and '<robot name="vsa_cubebot">' in urdf


@pytest.mark.parametrize('trial', ['stiff', 'soft', 'optimal'])
def test_pen_tip_from_tf_equals_the_simulators_pen_tip_at_every_sample(demo, trial):
    out, _ = demo
    scene = read_scene(_bag(out, trial))
    t, tips = scene.tips
    assert len(t) == int(PERIOD * 200)
    tf_stamps = set(scene.frames['cube4_link'].stamps.tolist())
    assert set(t.tolist()) <= tf_stamps                   # a /tf message at every pen-tip stamp
    err = np.array([np.abs(scene.pose('pen_tip', 'base_link', int(ti))[:3, 3] - p).max() for ti, p in zip(t, tips)])
    assert err.max() < 1e-9
    # and the world frame is z up: the drawing plane's normal (+y0) is world +z
    assert np.allclose(scene.pose('base_link', 'world', int(t[0]))[:3, :3] @ [0, 1, 0], [0, 0, 1])


def test_scene_markers_namespaces_ids_and_the_achieved_stiffness(demo):
    from vsa_cubebot_control.design_setup import load_chain
    from vsa_cubebot_control.viz.geometry import cartesian_stiffness
    out, _ = demo
    reader = BagReader(_bag(out))
    scene = m.deserialize(m.MarkerArray, _all(reader, '/drawing_markers/scene')[-1]).markers
    keys = {(x.ns, x.id) for x in scene}
    assert {('desired_circle', 0), ('surface', 0)} <= keys
    planned = sorted((x for x in scene if x.ns == 'planned_stiffness'), key=lambda x: x.id)
    desired = [x for x in scene if x.ns == 'desired_stiffness']
    assert [x.id for x in planned] == list(range(12)) and len(desired) == 12
    surface = next(x for x in scene if x.ns == 'surface')
    assert surface.type == m.Marker.TRIANGLE_LIST and len(surface.points) % 3 == 0 and len(surface.points) > 1000
    # the ellipsoid of planned point k rebuilt from the marker (semi-axis = 1 mm x sqrt(k)) equals
    # (J K_q^-1 J^T)^-1 from the bag's own stiffness trajectory at the pen position the marker sits at
    traj = m.deserialize(m.JointTrajectory, _all(reader, '/circle/stiffness_trajectory')[-1])
    values = np.array([p.positions for p in traj.points])
    chain = load_chain()
    tips = chain.fk(values[:, :4])[:, :3, 3]
    for mk in planned:
        c = np.array([mk.pose.position.x, mk.pose.position.y, mk.pose.position.z])
        k = int(np.argmin(np.linalg.norm(tips - c, axis=1)))
        assert np.linalg.norm(tips[k] - c) < 1e-12
        R = matrix_from_wxyz((mk.pose.orientation.w, mk.pose.orientation.x, mk.pose.orientation.y, mk.pose.orientation.z))
        eig = (np.array([mk.scale.x, mk.scale.y, mk.scale.z]) / 2 / 1e-3) ** 2
        K = cartesian_stiffness(chain.position_jacobian(values[k, :4]), values[k, 4:])
        assert np.allclose(R @ np.diag(eig) @ R.T, K, rtol=1e-6, atol=1e-6 * np.abs(K).max())
    # Sigma_d: stiff in the plane, 10x softer along its normal (sigma_ratio of the config)
    d = desired[0]
    assert sorted([d.scale.x, d.scale.y, d.scale.z]) == pytest.approx(
        sorted([d.scale.x, d.scale.y, d.scale.z])[0] * np.array([1.0, np.sqrt(10.0), np.sqrt(10.0)]), rel=1e-9)


def test_live_markers_trace_pieces_rebuild_the_pen_path_and_tracking_error_matches_the_metric(demo):
    from vsa_cubebot_control.metrics.drawing import in_plane_errors
    out, _ = demo
    reader = BagReader(_bag(out))
    live = [mk for d in _all(reader, '/drawing_markers/live') for mk in m.deserialize(m.MarkerArray, d).markers]
    pieces = [mk for mk in live if mk.ns == 'pen_trace' and mk.action == m.Marker.ADD]
    assert [p.id for p in pieces] == list(range(len(pieces)))          # stable, consecutive ids
    assert live[0].ns == 'pen_trace' and live[0].action == m.Marker.DELETEALL
    assert {mk.ns for mk in live} >= {'pen_trace', 'contact_force', 'live_stiffness'}
    traced = np.array([[p.x, p.y, p.z] for piece in pieces for p in piece.points])
    tips = extract.stamped_floats(_all(reader, '/vsa_cube_sim/pen_tip'), 3)
    # every traced point is a pen tip, and consecutive pieces share their joint point
    assert min(np.abs(tips - q).max(axis=1).min() for q in traced) == 0.0
    assert all(a.points[-1] == b.points[0] for a, b in zip(pieces, pieces[1:]))
    err = extract.stamped_floats(_all(reader, '/drawing_markers/tracking_error'), 3)
    assert len(err) == len(tips)
    path = m.deserialize(m.Path, _all(reader, '/circle/desired_path')[-1])
    pts = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in path.poses])
    metric = in_plane_errors(tips, pts, [0.0, 1.0, 0.0])
    # exact circle vs the metric's 100-gon: they differ by at most the chord sagitta (0.02 mm)
    assert np.abs(np.hypot(err[:, 0], err[:, 1]) - metric).max() < 5e-5
    assert np.abs(err[:, 2] - (tips[:, 1] - pts[:, 1].mean())).max() < 1e-12     # height above y0 = 0


def _red_centroid(rgb):
    mask = (rgb[:, :, 0] > 200) & (rgb[:, :, 1] < 70) & (rgb[:, :, 2] < 70)
    rows, cols = np.nonzero(mask)
    assert rows.size >= 4, 'no pen-tip dot in the image'
    return cols.mean(), rows.mean()


def test_demo_writes_one_animation_per_trial_that_is_not_blank(demo):
    from PIL import Image
    out, report = demo
    for name in ('stiff', 'soft', 'optimal'):
        gif = out / f'{name}.gif'
        assert str(gif) in report['animations']
        im = Image.open(gif)
        # one frame per 1/FPS s of the bag's sim time, 0 .. PERIOD - 5 ms (the last 200 Hz step)
        assert im.format == 'GIF' and im.n_frames == int((PERIOD - 0.005) * FPS) + 1
        im.seek(im.n_frames // 2)
        rgb = np.asarray(im.convert('RGB'), dtype=float)
        assert rgb.std() > 20.0                  # not blank
        _red_centroid(rgb.astype(np.uint8))


def test_render_still_and_gif_draw_the_pen_tip_where_the_bag_has_it(demo, tmp_path):
    from PIL import Image
    from vsa_cubebot_control.viz.render import render
    out, _ = demo
    bag = _bag(out)
    scene = read_scene(bag)
    t, tips = scene.tips
    png = render(bag, tmp_path / 'still.png', end_s=1.0)
    rgb = np.asarray(Image.open(png.path).convert('RGB'))
    assert rgb.shape[:2] == (png.size[1], png.size[0]) and rgb.astype(float).std() > 20.0
    # the bag's own pen tip (/vsa_cube_sim/pen_tip at the frame's time), projected with the camera
    k = int(np.searchsorted(t, t[0] + int(1.0e9), side='right')) - 1
    world = scene.pose('base_link', 'world', int(t[k])) @ np.append(tips[k], 1.0)
    col, row = png.pixel_of(world[:3])
    ccol, crow = _red_centroid(rgb)
    assert np.hypot(ccol - col, crow - row) < 2.0
    gif = render(bag, tmp_path / 'clip.gif', start_s=0.5, end_s=1.5, fps=10)
    assert gif.frames == 11
    im = Image.open(gif.path)
    for j in (0, 5, 10):
        im.seek(j)
        frame = np.asarray(im.convert('RGB'))
        tt = t[0] + int(round((0.5 + j / 10) * 1e9))
        k = int(np.searchsorted(t, tt, side='right')) - 1
        world = scene.pose('base_link', 'world', int(t[k])) @ np.append(tips[k], 1.0)
        col, row = gif.pixel_of(world[:3])
        ccol, crow = _red_centroid(frame)
        assert np.hypot(ccol - col, crow - row) < 2.5, j


def test_render_errors_are_one_line_exit_2(run_cli, demo, tmp_path):
    out, _ = demo
    r = run_cli('render', str(_bag(out)), '--out', str(tmp_path / 'x.jpg'))
    assert r.returncode == 2 and '.png' in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run_cli('render', str(tmp_path / 'missing.mcap'))
    assert r.returncode == 2 and 'missing.mcap' in r.stderr
    r = run_cli('render', str(_bag(out)), '--start', '2', '--end', '1')
    assert r.returncode == 2 and '--end' in r.stderr
    assert not list(tmp_path.iterdir())        # nothing written


def test_analyze_lists_the_viz_topics_and_checks_tf_against_the_pen_tip(run_cli, demo):
    out, report = demo
    r = run_cli('analyze', str(_bag(out)), '--json')
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    trial = next(t for t in report['trials'] if t['name'] == 'optimal')
    for key in ('name', 'mse_mm2', 'contact_share', 'peak_force_n', 'mean_force_n', 'bag', 'details'):
        assert key in d
    assert d['mse_mm2'] == pytest.approx(trial['mse_mm2'])
    v = d['visualization']
    assert v['robot']['name'] == 'vsa_cubebot' and v['tf_frames'] == [f'cube{i}_link' for i in range(1, 5)]
    assert v['tf_rate_hz'] == pytest.approx(200.0, rel=1e-3)
    assert v['pen_tip_samples_with_tf'] == v['pen_tip_samples'] == int(PERIOD * 200)
    assert v['pen_tip_tf_vs_topic_max_m'] < 1e-9
    assert v['marker_namespaces']['planned_stiffness'] == 12 and 'surface' in v['marker_namespaces']
    assert not [s for s in d['details']['skipped_topics'] if s['topic'] in ('/tf', '/robot_description')]
    text = run_cli('analyze', str(_bag(out))).stdout
    assert 'robot: vsa_cubebot' in text and 'pen tip from TF' in text


def _panel_ids(node):
    if isinstance(node, str):
        return [node]
    return _panel_ids(node['first']) + _panel_ids(node['second'])


def test_foxglove_layout_opens_the_demo_bag_topics(demo):
    """config/foxglove/vsa_cubebot_drawing.json: a 3D panel (URDF from /robot_description, TF from the
    world frame, the markers), plots of the tracking error and the contact force, diagnostics; every
    topic it names is in a demo bag with the fields it plots."""
    from pathlib import Path
    layout = json.loads((Path(__file__).resolve().parent.parent / 'config/foxglove/vsa_cubebot_drawing.json')
                        .read_text())
    panels = layout['configById']
    assert sorted(_panel_ids(layout['layout'])) == sorted(panels)
    kinds = {pid.split('!')[0] for pid in panels}
    assert {'3D', 'Plot', 'DiagnosticSummary'} <= kinds
    out, _ = demo
    topics = BagReader(_bag(out)).topics()
    three_d = next(v for k, v in panels.items() if k.startswith('3D!'))
    assert three_d['followTf'] == 'world' and three_d['topics']['/robot_description']['visible']
    for topic, cfg in three_d['topics'].items():
        if cfg['visible'] and not topic.startswith('/servo_markers'):
            assert topic in topics, topic
    plotted = [p['value'] for k, v in panels.items() if k.startswith('Plot!') for p in v['paths']]
    assert any(p.startswith('/drawing_markers/tracking_error.') for p in plotted)
    assert any(p.startswith('/vsa_cube_sim/contact_wrench.') for p in plotted)
    reader = BagReader(_bag(out))
    for path in plotted:
        topic, _, fields = path.partition('.')
        assert topic in topics, topic
        msg = m.deserialize(topics[topic].ros_type, next(reader.messages(topics=[topic])).data)
        for name in fields.split('.'):
            msg = getattr(msg, name)
        assert isinstance(msg, float), path
    diag = next(v for k, v in panels.items() if k.startswith('DiagnosticSummary!'))
    assert diag['topicToRender'] == '/diagnostics' and '/diagnostics' in topics


@pytest.mark.parametrize('trial', ['optimal', 'soft'])
def test_export_fast_and_general_paths_write_the_same_bytes_for_the_demo_bags(demo, trial, tmp_path):
    from vsa_cubebot_control.bags.export import export_csv
    out, _ = demo
    fast = export_csv(_bag(out, trial), tmp_path / 'fast')
    general = export_csv(_bag(out, trial), tmp_path / 'general', fast=False)
    assert [t.topic for t in fast.topics] == [t.topic for t in general.topics]
    assert any(t.fast for t in fast.topics) and not any(t.fast for t in general.topics)
    for a, b in zip(fast.topics, general.topics):
        assert a.messages == b.messages, a.topic
        if a.messages:
            assert open(a.file, 'rb').read() == open(b.file, 'rb').read(), a.topic
