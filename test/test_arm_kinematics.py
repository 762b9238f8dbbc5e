"""DH chain: Table I loaded from config/, FK and Jacobians against Pinocchio and finite differences."""

import numpy as np
import pinocchio as pin
import pytest

from vsa_cubebot_control.arm.dh import DHChain
from vsa_cubebot_control.arm.pinocchio_model import TOOL_FRAME, build_model
from vsa_cubebot_control.config_files import parameters_from_yaml, read_yaml, share_file
from vsa_cubebot_control.errors import ConfigError, InputError
from vsa_cubebot_control.design_setup import load_chain

RNG = np.random.default_rng(20240)


@pytest.fixture(scope='module')
def chain():
    return load_chain()


def test_default_config_is_table_one(chain):
    # seed 000, Table I: alpha = -pi/2, pi/2, -pi/2, 0; a4 = 170 mm; d3 = 160 mm
    assert chain.n == 4
    np.testing.assert_allclose(chain.alpha, [-np.pi / 2, np.pi / 2, -np.pi / 2, 0.0], atol=0)
    np.testing.assert_allclose(chain.a, [0, 0, 0, 0.170], atol=0)
    np.testing.assert_allclose(chain.d, [0, 0, 0.160, 0], atol=0)
    assert chain.joint_names == tuple(f'cube{i}_shaft_joint' for i in range(1, 5))
    assert chain == DHChain.vsa_cubebot() and hash(chain) == hash(DHChain.vsa_cubebot())
    assert chain != DHChain(a=chain.a, alpha=chain.alpha, d=chain.d * 2, joint_names=chain.joint_names)


def test_fk_by_hand_at_zero(chain):
    # q = 0: R03 = Rx(-pi/2), upper arm along z0 (160 mm), forearm along x0 (170 mm)
    T = chain.fk(np.zeros(4))
    np.testing.assert_allclose(T[:3, 3], [0.170, 0.0, 0.160], atol=1e-15)
    np.testing.assert_allclose(T[:3, :3], [[1, 0, 0], [0, 0, 1], [0, -1, 0]], atol=1e-15)
    # q2 = pi/2 swings the upper arm onto x0: tip at 160 + 170 mm
    T = chain.fk([0.0, np.pi / 2, 0.0, 0.0])
    np.testing.assert_allclose(np.linalg.norm(T[:3, 3]), np.hypot(0.160, 0.170), atol=1e-15)


def _random_chain(n=6):
    return DHChain(a=RNG.uniform(-0.3, 0.3, n), alpha=RNG.uniform(-np.pi, np.pi, n),
                   d=RNG.uniform(-0.3, 0.3, n), theta_offset=RNG.uniform(-1, 1, n))


@pytest.mark.parametrize('which', ['cubebot', 'random'])
def test_fk_and_jacobian_match_pinocchio(chain, which):
    ch = chain if which == 'cubebot' else _random_chain()
    model = build_model(ch)
    data = model.createData()
    fid = model.getFrameId(TOOL_FRAME)
    q = RNG.uniform(-np.pi, np.pi, (40, ch.n))
    T = ch.fk(q)
    J = ch.jacobian(q)
    assert T.shape == (40, 4, 4) and J.shape == (40, 6, ch.n)
    for k in range(len(q)):
        pin.framesForwardKinematics(model, data, q[k])
        np.testing.assert_allclose(T[k], data.oMf[fid].homogeneous, atol=1e-13)
        Jp = pin.computeFrameJacobian(model, data, q[k], fid, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(J[k], Jp, atol=1e-13)
        np.testing.assert_allclose(ch.position_jacobian(q[k]), Jp[:3], atol=1e-13)


FD_STEP = 1e-6   # rad, central differences


def _plus_minus(f, q, j, h=FD_STEP):
    """``f`` at ``q`` with joint ``j`` moved by +h and by -h (rad)."""
    dq = np.zeros(q.shape[-1])
    dq[j] = h
    return f(q + dq), f(q - dq)


def test_jacobian_matches_finite_differences(chain):
    q = RNG.uniform(-np.pi, np.pi, (10, 4))
    J = chain.jacobian(q)
    h = FD_STEP
    for j in range(4):
        Tp, Tm = _plus_minus(chain.fk, q, j)
        dp = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
        np.testing.assert_allclose(J[:, :3, j], dp, atol=1e-8)
        for k in range(len(q)):  # angular: log of the relative rotation, base coordinates
            w = pin.log3(Tp[k, :3, :3] @ Tm[k, :3, :3].T) / (2 * h)
            np.testing.assert_allclose(J[k, 3:, j], w, atol=1e-8)


def test_position_jacobian_derivative_matches_finite_differences(chain):
    q = RNG.uniform(-np.pi, np.pi, (8, 4))
    H = chain.position_jacobian_derivative(q)
    h = FD_STEP
    for j in range(4):
        plus, minus = _plus_minus(chain.position_jacobian, q, j)
        fd = (plus - minus) / (2 * h)
        np.testing.assert_allclose(H[..., j], fd, atol=1e-8)


def test_bad_joint_input(chain):
    with pytest.raises(InputError, match=r'q\[1, 2\].*finite'):
        chain.fk([[0, 0, 0, 0], [0, 0, np.nan, 0]])
    with pytest.raises(InputError, match='shape'):
        chain.jacobian(np.zeros((3, 5)))
    with pytest.raises(InputError, match='inf'):
        DHChain(a=[0, np.inf], alpha=[0, 0], d=[0, 0])
    with pytest.raises(InputError, match='dh.alpha'):
        DHChain(a=[0, 0], alpha=[0], d=[0, 0])


def _params():
    return parameters_from_yaml(read_yaml(share_file('config/vsa_cubebot_arm.yaml')), 'x')


@pytest.mark.parametrize('key, value, message', [
    ('arm.dh.a_mm', None, 'missing key "arm.dh.a_mm"'),
    ('arm.dh.d_mm', 'oops', '"arm.dh.d_mm" must be a non-empty list of numbers'),
    ('arm.dh.alpha_deg', [-90.0, 90.0], '"arm.dh.alpha_deg" has 2 entries, expected 4'),
    ('arm.joint_names', [1, 2, 3, 4], '"arm.joint_names" must be a non-empty list of strings'),
    ('arm.dh.a_mm', [0.0, 0.0, float('nan'), 170.0], 'finite'),
    ('arm.dh.convention', 'modified', 'only "standard"'),
])
def test_malformed_config(key, value, message):
    params = _params()
    if value is None:
        del params[key]
    else:
        params[key] = value
    with pytest.raises(ConfigError, match=message.replace('(', r'\(').replace(')', r'\)')):
        DHChain.from_parameters(params, 'arm.yaml')


def test_load_chain_from_a_file(tmp_path):
    f = tmp_path / 'arm.yaml'
    f.write_text('/**:\n  ros__parameters:\n    arm:\n      joint_names: [j1, j2]\n'
                 '      dh: {a_mm: [100.0, 50], d_mm: [0, 0], alpha_deg: [0, 0]}\n')
    ch = load_chain(f)
    np.testing.assert_allclose(ch.fk([0.0, 0.0])[:3, 3], [0.150, 0, 0], atol=1e-15)
    np.testing.assert_allclose(ch.fk([np.pi / 2, 0.0])[:3, 3], [0, 0.150, 0], atol=1e-15)
    f.write_text('/**:\n  ros__parameters:\n    arm:\n      joint_names: [j1, j2]\n')
    with pytest.raises(ConfigError, match='arm.yaml.*missing key "arm.dh.a_mm"'):
        load_chain(f)
