"""viz.geometry: the achieved Cartesian stiffness, ellipsoids, the surface mesh and the circle offset."""

import numpy as np
import pytest

from vsa_cubebot_control.arm.dh import DHChain
from vsa_cubebot_control.errors import InputError
from vsa_cubebot_control.sim.surface import WavySurface
from vsa_cubebot_control.transport import messages as m
from vsa_cubebot_control.viz import geometry


def test_cartesian_stiffness_is_the_minimum_elastic_energy_per_tip_displacement():
    """K_x of (J K_q^-1 J^T)^-1 checked against its meaning: the least joint spring energy
    1/2 dq^T K_q dq over all dq with J dq = dx equals 1/2 dx^T K_x dx (solved here as a KKT system)."""
    chain = DHChain.vsa_cubebot()
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.uniform(-1.5, 1.5, 4) + np.array([0, 1.2, 0, -0.5])
        k = rng.uniform(3.35, 11.59, 4)
        J = chain.position_jacobian(q)
        K = geometry.cartesian_stiffness(J, k)
        dx = rng.normal(size=3) * 1e-3
        kkt = np.block([[np.diag(k), J.T], [J, np.zeros((3, 3))]])
        dq = np.linalg.solve(kkt, np.concatenate([np.zeros(4), dx]))[:4]
        assert np.allclose(J @ dq, dx)
        assert 0.5 * dq @ (k * dq) == pytest.approx(0.5 * dx @ K @ dx, rel=1e-9)
    Jn = chain.position_jacobian(np.tile([0.0, 1.2, 0.0, -0.5], (5, 1)))
    assert geometry.cartesian_stiffness(Jn, np.full((5, 4), 5.0)).shape == (5, 3, 3)
    with pytest.raises(InputError):
        geometry.cartesian_stiffness(J, [1.0, 0.0, 1.0, 1.0])


def test_ellipsoid_axes_are_eigenvectors_with_sqrt_lengths():
    R0, _ = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))
    K = R0 @ np.diag([16.0, 160.0, 2500.0]) @ R0.T
    R, semi = geometry.ellipsoid(K, 1e-3)
    assert np.linalg.det(R) == pytest.approx(1.0)
    assert semi == pytest.approx([4e-3, 1e-3 * np.sqrt(160.0), 50e-3])
    for i in range(3):
        assert np.allclose(K @ R[:, i], (semi[i] / 1e-3) ** 2 * R[:, i])


def test_surface_triangles_lie_on_the_surface_in_the_base_frame():
    surf = WavySurface(0.0117, 0.0286, offset=-0.0075)
    c = np.array([0.265, 0.0, 0.0])
    R = np.column_stack([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])    # e1 = x0, e2 = n x e1, n = +y0
    P = geometry.surface_triangles(surf.height, c, R, 0.05, 10)
    assert P.shape == (10 * 10 * 6, 3)
    local = (P - c) @ R
    assert np.allclose(local[:, 2], surf.height(local[:, 0], local[:, 1]))
    assert np.abs(local[:, :2]).max() == pytest.approx(0.05)


def test_circle_error_is_zero_on_the_circle_and_radial_off_it():
    c = np.array([0.265, 0.0, 0.0])
    R = np.column_stack([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    ang = np.linspace(0, 2 * np.pi, 7)
    on = c + 0.045 * (np.outer(np.cos(ang), R[:, 0]) + np.outer(np.sin(ang), R[:, 1]))
    assert np.abs(geometry.circle_error(on, c, 0.045, R)).max() < 1e-15
    off = c + 0.047 * R[:, 1] + 0.002 * R[:, 2]      # 2 mm outside at 90 deg, 2 mm above the plane
    assert geometry.circle_error(off, c, 0.045, R) == pytest.approx([0.0, 0.002, 0.002])
    centre, radius, rot = geometry.circle_of_path(on[:-1])
    assert np.allclose(centre, c) and radius == pytest.approx(0.045) and np.allclose(rot[:, 2], [0, 1, 0])


def test_tf_message_bytes_equal_the_mirror_and_rosbags():
    rosbags = pytest.importorskip('rosbags.typesys')
    ts = rosbags.get_typestore(rosbags.Stores.ROS2_JAZZY)
    entries = [(7, 5, 'base_link', 'cube1_link', (0.1, -0.2, 0.3), (0.0, 0.0, 0.38268343, 0.92387953)),
               (7, 5, 'cube1_link', 'c', (1e-3, 2.0, -3.5), (0.5, 0.5, 0.5, 0.5))]
    data = m.tf_message_bytes(entries)
    mirror = m.TFMessage(transforms=[m.TransformStamped(
        header=m.Header(stamp=m.Time(sec=s, nanosec=n), frame_id=p), child_frame_id=ch,
        transform=m.Transform(translation=m.Vector3(x=x[0], y=x[1], z=x[2]),
                              rotation=m.Quaternion(x=r[0], y=r[1], z=r[2], w=r[3])))
        for s, n, p, ch, x, r in entries])
    assert data == m.serialize(mirror)
    theirs = ts.deserialize_cdr(data, 'tf2_msgs/msg/TFMessage')
    assert [t.child_frame_id for t in theirs.transforms] == ['cube1_link', 'c']
    assert theirs.transforms[1].transform.translation.y == 2.0 and theirs.transforms[0].header.stamp.nanosec == 5
    assert m.tf_message_bytes([]) == m.serialize(m.TFMessage())


def test_vector3_stamped_bytes_equal_the_mirror():
    v = m.Vector3Stamped(header=m.Header(stamp=m.Time(sec=4, nanosec=9), frame_id='drawing_plane'),
                         vector=m.Vector3(x=1e-3, y=-2.5, z=7.0))
    assert m.vector3_stamped_bytes(4, 9, 'drawing_plane', (1e-3, -2.5, 7.0)) == m.serialize(v)
    assert m.vector3_stamped_bytes(0, 0, '', (0, 0, 0)) == m.serialize(m.Vector3Stamped())


def test_joint_state_and_stamped_message_readers():
    from vsa_cubebot_control.bags import extract
    js = m.JointState(header=m.Header(stamp=m.Time(sec=3, nanosec=7), frame_id='x'), name=['a', 'bb', 'ccc'],
                      position=[1.0, -2.0, 3.5], velocity=[], effort=[0.1, 0.2, 0.3])
    assert extract.joint_state_message(m.serialize(js)) == (3_000_000_007, ['a', 'bb', 'ccc'], [1.0, -2.0, 3.5])
    ps = m.PointStamped(header=m.Header(stamp=m.Time(sec=1), frame_id='base_link'), point=m.Point(x=1, y=2, z=3))
    assert extract.stamped_message(m.serialize(ps), 3) == (1_000_000_000, (1.0, 2.0, 3.0))
    from vsa_cubebot_control.errors import BagError
    with pytest.raises(BagError):
        extract.joint_state_message(m.serialize(js)[:30])


def test_point_circle_error_equals_the_array_version():
    rng = np.random.default_rng(4)
    pts = rng.normal(size=(40, 3))
    c, r, R = geometry.circle_of_path(np.column_stack([np.cos(np.linspace(0, 6, 40)), np.sin(np.linspace(0, 6, 40)),
                                                       np.zeros(40)]) @ np.linalg.qr(rng.normal(size=(3, 3)))[0] + 0.3)
    one = geometry.PointCircleError(c, r, R)
    assert np.abs(np.array([one(list(p)) for p in pts]) - geometry.circle_error(pts, c, r, R)).max() < 1e-15
    assert one(list(c)) == pytest.approx(tuple(geometry.circle_error(c, c, r, R)), abs=1e-15)  # the centre: rho = 0


def test_tf_message_reader_and_vectorised_rotations_match_the_generic_decode():
    from vsa_cubebot_control.bags import extract
    from vsa_cubebot_control.errors import BagError
    from vsa_cubebot_control.rotations import matrices_from_xyzw, matrix_from_wxyz
    rng = np.random.default_rng(8)
    entries = [(int(rng.integers(-3, 10**6)), int(rng.integers(0, 10**9)), 'base_link' * k, f'f{k}é',
                tuple(rng.normal(size=3)), tuple(rng.normal(size=4))) for k in range(5)]
    data = m.tf_message_bytes(entries)
    got = extract.tf_message(data)
    mirror = m.deserialize(m.TFMessage, data)
    assert [(ns, p, c) for ns, p, c, _ in got] == [
        (t.header.stamp.sec * 10**9 + t.header.stamp.nanosec, t.header.frame_id, t.child_frame_id) for t in mirror.transforms]
    assert [g[3] for g in got] == [tuple(x) + tuple(q) for *_, x, q in entries]
    with pytest.raises(BagError):
        extract.tf_message(data[:-9])
    q = rng.normal(size=(50, 4))
    R = matrices_from_xyzw(q)
    assert np.abs(R - np.array([matrix_from_wxyz((w, x, y, z)) for x, y, z, w in q])).max() < 1e-14
    with pytest.raises(InputError):
        matrices_from_xyzw([[0.0, 0.0, 0.0, 0.0]])
