"""`vsa-cubebot plan --json` carries a module preset per joint and point (datasheet lookup)."""

import json
from pathlib import Path

import numpy as np
import pytest

from vsa_cubebot_control.errors import InputError
from vsa_cubebot_control.experiments.circle_design import design_circle, joint_presets
from vsa_cubebot_control.vsa.module_config import load_vsa_config

A, K = 6.7328, 0.0222
REPO = Path(__file__).resolve().parent.parent


def _acosh_preset(sigma):
    # set A, symmetric springs: sigma = 2 a k cosh(a p)
    return np.arccosh(np.asarray(sigma) / (2 * A * K)) / A


def test_plan_json_has_a_preset_per_joint_and_point(run_cli):
    res = run_cli('plan', '--json', '--points', '12')
    assert res.returncode == 0, res.stderr
    plan = json.loads(res.stdout)
    assert plan['units']['preset'] == 'rad'
    assert plan['design']['presets_clamped'] == 0
    x = np.array([p['stiffness'] for p in plan['points']])
    preset = np.array([p['preset'] for p in plan['points']])
    assert preset.shape == x.shape == (12, 4)
    assert np.allclose(preset, _acosh_preset(x), atol=2e-5)
    # every preset within what the module can do: 0.4616 (3.35 Nm/rad) .. 0.6462 (11.59 Nm/rad)
    assert np.all((preset > 0.461) & (preset < 0.647))


def test_design_stores_presets_from_the_module_config(tmp_path):
    # module 3 (joint 3) carries a measured curve: linear 3..12 Nm/rad over 0.4..0.7 rad (2 points)
    (tmp_path / 'm3.csv').write_text('preset_rad,stiffness_Nm_per_rad\n0.4,3.0\n0.7,12.0\n')
    text = (REPO / 'config/vsa_cube.yaml').read_text().replace(
        'datasheet: datasheets/vsa_cube.csv', f'datasheet: {REPO}/config/datasheets/vsa_cube.csv')
    text += '      modules:\n        id_3:\n          curve: m3.csv\n'
    (tmp_path / 'vsa_cube.yaml').write_text(text)
    modules = load_vsa_config(tmp_path / 'vsa_cube.yaml')
    d = design_circle(points=6, modules=modules)
    assert d.preset.shape == (6, 4) and not d.preset_clamped.any()
    others = [0, 1, 3]
    assert np.allclose(d.preset[:, others], _acosh_preset(d.stiffness[:, others]), atol=2e-5)
    assert np.allclose(d.preset[:, 2], 0.4 + (d.stiffness[:, 2] - 3.0) / 30.0)  # the measured line
    assert d.plan()['points'][3]['preset'] == pytest.approx(d.preset[3].tolist())


def test_joint_presets_flags_out_of_range_and_checks_the_joint_count():
    modules = load_vsa_config()
    preset, clamped = joint_presets(np.array([[1.0, 3.35, 11.59, 20.0]]), modules)
    assert clamped.tolist() == [[True, False, False, True]]
    assert preset[0, 0] == pytest.approx(preset[0, 1]) and preset[0, 3] == pytest.approx(preset[0, 2])
    with pytest.raises(InputError, match='one per joint'):
        joint_presets(np.ones((2, 3)) * 5.0, modules)
