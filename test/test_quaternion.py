"""
Tests of tethered_ukf.quaternion against scipy.spatial.transform.Rotation.

scipy orders quaternions x, y, z, w; the package is scalar first. The tests reorder with
plain indexing (``XYZW``/``WXYZ`` below), not with the functions under test, so the oracle
stays independent.
"""

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from tethered_ukf import quaternion as qt

XYZW = [1, 2, 3, 0]   # wxyz -> xyzw
WXYZ = [3, 0, 1, 2]   # xyzw -> wxyz


def random_quaternions(m, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.standard_normal((4, m))
    return q / np.linalg.norm(q, axis=0)


def scipy_rotation(q):
    return Rotation.from_quat(np.asarray(q)[XYZW].T)


def same_rotation(q_a, q_b):
    """Max distance between quaternions up to the sign ambiguity q ~ -q (per column)."""
    q_a, q_b = np.atleast_2d(q_a.T).T, np.atleast_2d(q_b.T).T
    return np.max(np.minimum(np.abs(q_a - q_b).max(axis=0), np.abs(q_a + q_b).max(axis=0)))


def test_rotation_matrix_matches_scipy():
    q = random_quaternions(500)
    expected = scipy_rotation(q).as_matrix()
    got = qt.rotation_matrix(q)
    assert got.shape == (500, 3, 3)
    assert np.abs(got - expected).max() < 1e-14
    for k in (0, 17, 499):
        single = qt.rotation_matrix(q[:, k])
        assert single.shape == (3, 3)
        np.testing.assert_array_equal(single, got[k])


def test_rotation_matrix_is_eq39_body_to_inertial():
    # 90 deg yaw: the body's forward axis h1 points north (n2) in ENU
    q = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    np.testing.assert_allclose(qt.rotation_matrix(q) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0],
                               atol=1e-15)


def test_multiply_is_composition():
    p, q = random_quaternions(300, 1), random_quaternions(300, 2)
    expected = (scipy_rotation(p) * scipy_rotation(q)).as_quat().T[WXYZ]
    got = qt.multiply(p, q)
    assert got.shape == (4, 300)
    assert same_rotation(got, expected) < 1e-14
    # the Hamilton product itself (not just the rotation): i j = k, j i = -k
    i, j, k = np.eye(4)[1], np.eye(4)[2], np.eye(4)[3]
    np.testing.assert_array_equal(qt.multiply(i, j), k)
    np.testing.assert_array_equal(qt.multiply(j, i), -k)
    # one quaternion against many, both ways
    np.testing.assert_allclose(qt.multiply(p[:, 0], q)[:, 5], qt.multiply(p[:, 0], q[:, 5]),
                               atol=1e-15)
    np.testing.assert_allclose(qt.multiply(p, q[:, 0])[:, 5], qt.multiply(p[:, 5], q[:, 0]),
                               atol=1e-15)


def test_conjugate_and_normalise():
    q = random_quaternions(50, 3)
    np.testing.assert_allclose(qt.rotation_matrix(qt.conjugate(q)),
                               scipy_rotation(q).inv().as_matrix(), atol=1e-14)
    np.testing.assert_allclose(qt.multiply(q, qt.conjugate(q)),
                               np.tile([[1.0], [0.0], [0.0], [0.0]], 50), atol=1e-15)
    scaled = q * np.linspace(0.1, 7.0, 50)
    n = qt.normalise(scaled)
    np.testing.assert_allclose(np.linalg.norm(n, axis=0), 1.0, atol=1e-15)
    np.testing.assert_allclose(n, q, atol=1e-15)
    with pytest.raises(ValueError, match='zero'):
        qt.normalise(np.zeros(4))


@pytest.mark.parametrize('angle', [0.0, 1e-12, 1e-8, 9.9e-5, 1e-4, 1.01e-4, 1e-2, 1.0, 3.0,
                                   np.pi])
def test_from_rotation_vector_matches_scipy(angle):
    axes = random_quaternions(20, 4)[1:]
    axes /= np.linalg.norm(axes, axis=0)
    phi = angle * axes
    expected = Rotation.from_rotvec(phi.T).as_quat().T[WXYZ]
    got = qt.from_rotation_vector(phi)
    # scipy keeps w >= 0 and so does exp(φ/2) for |φ| <= π: compare exactly, not up to sign
    np.testing.assert_allclose(got, expected, rtol=0, atol=2e-16)
    np.testing.assert_allclose(np.linalg.norm(got, axis=0), 1.0, atol=2e-16)
    if angle < np.pi:
        np.testing.assert_allclose(qt.to_rotation_vector(got), phi, rtol=1e-12, atol=1e-20)


def test_from_rotation_matrix_matches_scipy_including_half_turns():
    q = random_quaternions(500, seed=3)
    # every pivot of Shepperd's method: half turns about each axis (trace -1, one diagonal
    # element +1), the identity, and a hair off a half turn
    half_turns = Rotation.from_rotvec([[np.pi, 0, 0], [0, np.pi, 0], [0, 0, np.pi],
                                       [0, 0, 0], [np.pi - 1e-9, 0, 0], [1, 1, 1]]).as_quat()
    q = np.column_stack((q, half_turns[:, WXYZ].T))
    M = scipy_rotation(q).as_matrix()
    got = qt.from_rotation_matrix(M)
    assert got.shape == q.shape
    assert (got[0] >= 0.0).all()
    assert np.allclose(np.linalg.norm(got, axis=0), 1.0, atol=1e-15)
    assert same_rotation(got, q) < 1e-14
    assert np.abs(qt.rotation_matrix(got) - M).max() < 1e-14
    assert same_rotation(qt.from_rotation_matrix(M[7]), q[:, 7]) < 1e-14
    with pytest.raises(ValueError, match='shape'):
        qt.from_rotation_matrix(np.eye(4))


def test_to_rotation_vector_matches_scipy():
    q = random_quaternions(200, 5)
    np.testing.assert_allclose(qt.to_rotation_vector(q), scipy_rotation(q).as_rotvec().T,
                               atol=1e-13)
    np.testing.assert_allclose(qt.to_rotation_vector(-q), scipy_rotation(q).as_rotvec().T,
                               atol=1e-13)
    np.testing.assert_array_equal(qt.to_rotation_vector(np.array([1.0, 0, 0, 0])), 0.0)


def test_integrate_matches_scipy_composition():
    q = random_quaternions(100, 6)
    rng = np.random.default_rng(7)
    omega = rng.normal(0.0, 2.0, (3, 100))
    dt = 0.01
    expected = (scipy_rotation(q) * Rotation.from_rotvec((omega * dt).T)).as_quat().T[WXYZ]
    got = qt.integrate(q, omega, dt)
    assert same_rotation(got, expected) < 1e-15
    np.testing.assert_allclose(np.linalg.norm(got, axis=0), 1.0, atol=1e-15)
    # a single rate for many attitudes
    np.testing.assert_allclose(qt.integrate(q, omega[:, 0], dt)[:, 3],
                               qt.integrate(q[:, 3], omega[:, 0], dt), atol=1e-16)


def omega_matrix(w):
    """Eq. 43, written out independently: q̇ = -½ Ω(ω) q."""
    u4, u5, u6 = w
    return np.array([[0.0, u4, u5, u6],
                     [-u4, 0.0, -u6, u5],
                     [-u5, u6, 0.0, -u4],
                     [-u6, -u5, u4, 0.0]])


def test_integrate_solves_eq35_ode():
    # constant rate: q ⊗ exp(½ω dt) is the exact solution of q̇ = -½ Ω(ω) q (eqs. 35, 43)
    q0 = random_quaternions(1, 8)[:, 0]
    omega = np.array([0.7, -1.3, 2.1])
    t_end = 1.5
    sol = solve_ivp(lambda t, q: -0.5 * omega_matrix(omega) @ q, (0.0, t_end), q0,
                    method='DOP853', rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(qt.integrate(q0, omega, t_end), sol.y[:, -1], atol=1e-10)


def test_integrate_time_varying_rate_converges_to_ode():
    # piecewise-constant steps of a time-varying rate converge (2nd order) to the ODE
    q0 = random_quaternions(1, 9)[:, 0]

    def rate(t):
        return np.array([np.sin(3 * t), 0.5 * np.cos(2 * t), 1.0 + 0.3 * t])

    t_end = 1.0
    sol = solve_ivp(lambda t, q: -0.5 * omega_matrix(rate(t)) @ q, (0.0, t_end), q0,
                    method='DOP853', rtol=1e-12, atol=1e-14)
    errors = []
    for n in (100, 200):
        dt = t_end / n
        q = q0
        for k in range(n):
            q = qt.integrate(q, rate((k + 0.5) * dt), dt)   # midpoint rate
        errors.append(np.abs(q - sol.y[:, -1]).max())
        np.testing.assert_allclose(np.linalg.norm(q), 1.0, atol=1e-13)
    assert errors[0] < 1e-5
    assert 3.0 < errors[0] / errors[1] < 5.0   # second order


def test_rotation_rate_is_body_rate():
    # Ṙ = R [ω×] (body rates) by central differences of the integrated attitude
    q = random_quaternions(10, 10)
    omega = np.random.default_rng(11).normal(0.0, 1.0, (3, 10))
    h = 1e-6
    r_dot = (qt.rotation_matrix(qt.integrate(q, omega, h))
             - qt.rotation_matrix(qt.integrate(q, omega, -h))) / (2 * h)
    r = scipy_rotation(q).as_matrix()
    skew = np.array([np.cross(w, np.eye(3)).T for w in omega.T])   # columns ω × e_j
    for k in range(10):
        np.testing.assert_allclose(skew[k] @ np.ones(3), np.cross(omega[:, k], np.ones(3)))
    np.testing.assert_allclose(r_dot, r @ skew, atol=1e-8)


def test_skew_and_cross():
    rng = np.random.default_rng(12)
    a, b = rng.standard_normal((3, 40)), rng.standard_normal((3, 40))
    np.testing.assert_allclose(qt.cross(a, b), np.cross(a.T, b.T).T, atol=1e-15)
    np.testing.assert_allclose(qt.cross(a[:, 0], b), np.cross(a[:, 0], b.T).T, atol=1e-15)
    s = qt.skew(a)
    assert s.shape == (40, 3, 3)
    np.testing.assert_allclose(np.einsum('mij,jm->im', s, b), np.cross(a.T, b.T).T,
                               atol=1e-15)
    np.testing.assert_array_equal(qt.skew(a[:, 3]), s[3])


def test_rotate_and_rotate_inverse_match_scipy():
    q = random_quaternions(120, 13)
    v = np.random.default_rng(14).standard_normal((3, 120))
    rot = scipy_rotation(q)
    np.testing.assert_allclose(qt.rotate(q, v), rot.apply(v.T).T, atol=1e-14)
    np.testing.assert_allclose(qt.rotate_inverse(q, v), rot.apply(v.T, inverse=True).T,
                               atol=1e-14)
    # broadcasting: one vector, many rotations; one rotation, many vectors
    np.testing.assert_allclose(qt.rotate(q, v[:, 0]), rot.apply(v[:, 0]).T, atol=1e-14)
    np.testing.assert_allclose(qt.rotate(q[:, 0], v), rot[0].apply(v.T).T, atol=1e-14)
    assert qt.rotate(q[:, 0], v[:, 0]).shape == (3,)


def test_euler_matches_scipy_intrinsic_xyz():
    q = random_quaternions(1000, 15)
    expected = scipy_rotation(q).as_euler('XYZ')
    keep = np.abs(expected[:, 1]) < np.radians(89.0)   # away from gimbal lock
    got = qt.euler_from_quaternion(q)
    assert got.shape == (3, 1000)
    np.testing.assert_allclose(got[:, keep], expected[keep].T, atol=1e-12)
    # also sign-flipped quaternions give the same angles
    np.testing.assert_allclose(qt.euler_from_quaternion(-q), got, atol=1e-12)
    np.testing.assert_allclose(qt.euler_from_quaternion(q[:, 7]), got[:, 7], atol=0)


def test_euler_is_rx_ry_rz():
    roll, pitch, yaw = 0.3, -0.4, 1.2

    def rx(a):
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    def ry(a):
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])

    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    q = qt.quaternion_from_euler(roll, pitch, yaw)
    np.testing.assert_allclose(qt.rotation_matrix(q), rx(roll) @ ry(pitch) @ rz(yaw),
                               atol=1e-15)
    np.testing.assert_allclose(qt.euler_from_quaternion(q), [roll, pitch, yaw], atol=1e-15)


def test_quaternion_from_euler_matches_scipy():
    rng = np.random.default_rng(16)
    angles = np.stack((rng.uniform(-np.pi, np.pi, 300), rng.uniform(-1.5, 1.5, 300),
                       rng.uniform(-np.pi, np.pi, 300)))
    got = qt.quaternion_from_euler(*angles)
    assert got.shape == (4, 300)
    expected = Rotation.from_euler('XYZ', angles.T).as_quat().T[WXYZ]
    assert same_rotation(got, expected) < 1e-15
    np.testing.assert_allclose(qt.euler_from_quaternion(got), angles, atol=1e-12)


@pytest.mark.parametrize('offset', [0.0, 1e-12, 1e-9, 1e-7, 1e-5])
@pytest.mark.parametrize('sign', [1.0, -1.0])
def test_euler_at_and_near_gimbal_lock_keeps_the_rotation(offset, sign):
    pitch = sign * (np.pi / 2 - offset)
    for roll, yaw in ((0.4, -0.9), (-2.5, 3.0), (0.0, 1.0)):
        q = Rotation.from_euler('XYZ', [roll, pitch, yaw]).as_quat()[WXYZ]
        e = qt.euler_from_quaternion(q)
        assert abs(e[1] - pitch) < 3e-8
        rebuilt = Rotation.from_euler('XYZ', e)
        assert (rebuilt.inv() * scipy_rotation(q)).magnitude() < 1e-7


@settings(max_examples=200, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-1.55, 1.55), st.floats(-np.pi, np.pi))
def test_euler_round_trip(roll, pitch, yaw):
    q = qt.quaternion_from_euler(roll, pitch, yaw)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-15
    got = qt.euler_from_quaternion(q)
    expected = Rotation.from_euler('XYZ', [roll, pitch, yaw]).as_euler('XYZ')
    # ±π are the same roll/yaw: compare on the circle
    np.testing.assert_allclose(np.angle(np.exp(1j * (got - expected))), 0.0, atol=1e-9)


def test_xyzw_order():
    q = random_quaternions(30, 17)
    xyzw = qt.to_xyzw(q)
    np.testing.assert_array_equal(xyzw, q[XYZW])
    np.testing.assert_allclose(Rotation.from_quat(xyzw.T).as_matrix(), qt.rotation_matrix(q),
                               atol=1e-14)
    np.testing.assert_array_equal(qt.from_xyzw(xyzw), q)
    np.testing.assert_array_equal(qt.from_xyzw([0.0, 0.0, 0.0, 1.0]), [1.0, 0.0, 0.0, 0.0])


def test_shape_errors():
    with pytest.raises(ValueError, match=r'\(4,\)'):
        qt.rotation_matrix(np.zeros(3))
    with pytest.raises(ValueError, match=r'\(3,\)'):
        qt.from_rotation_vector(np.zeros((4, 2)))


def test_euler_batch_mixing_locked_and_free_columns():
    angles = np.array([[0.4, -2.5, 0.1, 1.0], [np.pi / 2, 0.3, -np.pi / 2, -1.2],
                       [-0.9, 3.0, 0.2, 0.5]])
    q = Rotation.from_euler('XYZ', angles.T).as_quat().T[WXYZ]
    batch = qt.euler_from_quaternion(q)
    for k in range(4):
        np.testing.assert_array_equal(batch[:, k], qt.euler_from_quaternion(q[:, k]))
    np.testing.assert_allclose(batch[:, [1, 3]], angles[:, [1, 3]], atol=1e-12)
    assert batch[2, 0] == 0.0 and batch[2, 2] == 0.0   # locked columns: yaw set to zero
