"""
Tests of tethered_ukf.model against geometry built independently with scipy.

The oracle here never calls the code under test: it places the anchor PS, the joint PH
and the centre of mass HO in space, moves them (scipy's Rotation for the attitude), and
reads the tether angles back by inverse kinematics (DESIGN §4):
``c3_H = Rᵀ (PH - PS) / |PH - PS|``, ``q3 = |PH - PS|``, ``q2 = asin(c3_H[0])``,
``q1 = atan2(-c3_H[1], c3_H[2])``.
"""

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tethered_ukf import model
from tethered_ukf.model import (
    BA, BG, BM, MeasurementInput, ModelParameters, NA, NBA, NBG, NBM, NG, NN, NV, NX, P,
    ProcessInput, Q, StepInput, TetheredHelicopterModel, V,
)

G = 9.80665
B0 = np.array([-0.96e-6, 27.07e-6, -33.81e-6])   # Seville 2012, ENU, T
E3 = np.array([0.0, 0.0, 1.0])
WXYZ = [3, 0, 1, 2]

PARAMS = ModelParameters(com_above_joint_m=0.3, imu_from_com_m=[0.05, -0.02, 0.10],
                         altimeter_from_joint_m=[0.25, 0.03, 0.05], gravity_m_s2=G,
                         earth_field_enu_T=B0)
MODEL = TetheredHelicopterModel(PARAMS)


def wxyz(rot):
    return rot.as_quat()[..., WXYZ].T


def tether_state(ps, ph, rot):
    """Inverse kinematics: [q1, q2, q3] from the anchor, the joint and the attitude."""
    d = ph - ps
    q3 = np.linalg.norm(d)
    c3_h = rot.inv().apply(d) / q3
    return np.array([np.arctan2(-c3_h[1], c3_h[2]), np.arcsin(c3_h[0]), q3])


@dataclasses.dataclass
class World:
    """A tethered helicopter moving with constant v, body rate ω and platform velocity."""

    ps: np.ndarray
    ho: np.ndarray
    rot: Rotation
    v: np.ndarray
    omega: np.ndarray
    vs: np.ndarray
    d: float = PARAMS.com_above_joint_m

    def at(self, t):
        rot = self.rot * Rotation.from_rotvec(self.omega * t)   # body rate: right-multiply
        ho = self.ho + self.v * t
        ps = self.ps + self.vs * t
        ph = ho - self.d * rot.apply(E3)
        return ps, ph, rot

    def p(self, t=0.0):
        return tether_state(*self.at(t))


def random_world(rng, max_q2_deg=75.0):
    while True:
        rot = Rotation.random(random_state=rng)
        ps = rng.normal(0.0, 5.0, 3)
        direction = rng.standard_normal(3)
        ph = ps + rng.uniform(2.0, 30.0) * direction / np.linalg.norm(direction)
        if abs(tether_state(ps, ph, rot)[1]) < np.radians(max_q2_deg):
            break
    ho = ph + PARAMS.com_above_joint_m * rot.apply(E3)
    return World(ps=ps, ho=ho, rot=rot, v=rng.normal(0.0, 3.0, 3),
                 omega=rng.normal(0.0, 1.0, 3), vs=rng.normal(0.0, 2.0, 3))


def wrap(a):
    return np.angle(np.exp(1j * a))


def fd_tether_rates(world, h=1e-5):
    diff = world.p(h) - world.p(-h)
    diff[0] = wrap(diff[0])   # q1 comes from atan2 and may jump by 2π
    return diff / (2 * h)


def state(p, q, v=(0, 0, 0), ba=(0, 0, 0), bg=(0, 0, 0), bm=(0, 0, 0)):
    x = np.zeros(NX)
    x[P], x[Q], x[V], x[BA], x[BG], x[BM] = p, q, v, ba, bg, bm
    return x


# ---------------------------------------------------------------- tether geometry (eq. 1)

def test_joint_rotation_and_tether_direction_match_scipy():
    rng = np.random.default_rng(1)
    q1, q2 = rng.uniform(-1.5, 1.5, 50), rng.uniform(-1.5, 1.5, 50)
    expected = Rotation.from_euler('XY', np.stack((q1, q2), axis=1)).as_matrix()  # Rx Ry
    c = model.joint_rotation(q1, q2)
    assert c.shape == (50, 3, 3)
    np.testing.assert_allclose(c, expected, atol=1e-15)
    np.testing.assert_allclose(model.joint_rotation(q1[4], q2[4]), expected[4], atol=1e-15)
    c3 = model.tether_direction_body(q1, q2)
    assert c3.shape == (3, 50)
    np.testing.assert_allclose(c3, expected[:, :, 2].T, atol=1e-15)
    np.testing.assert_allclose(model.tether_direction_body(0.2, q2)[:, 7],
                               model.tether_direction_body(0.2, q2[7]), atol=1e-16)


def test_position_from_anchor_matches_geometry():
    rng = np.random.default_rng(2)
    worlds = [random_world(rng) for _ in range(30)]
    p = np.stack([w.p() for w in worlds], axis=1)
    q = np.stack([wxyz(w.rot) for w in worlds], axis=1)
    expected = np.stack([w.ho - w.ps for w in worlds], axis=1)
    got = model.position_from_anchor(p, q, PARAMS.com_above_joint_m)
    np.testing.assert_allclose(got, expected, atol=1e-12)
    np.testing.assert_allclose(model.position_from_anchor(p[:, 3], q[:, 3], 0.3),
                               expected[:, 3], atol=1e-12)


# --------------------------------------------------------------- tether rates (eqs. 45-46)

def test_tether_rates_match_finite_differences_of_the_moving_geometry():
    rng = np.random.default_rng(3)
    worlds = [random_world(rng) for _ in range(300)]
    p = np.stack([w.p() for w in worlds], axis=1)
    q = np.stack([wxyz(w.rot) for w in worlds], axis=1)
    v = np.stack([w.v for w in worlds], axis=1)
    omega = np.stack([w.omega for w in worlds], axis=1)
    vs = np.stack([w.vs for w in worlds], axis=1)
    expected = np.stack([fd_tether_rates(w) for w in worlds], axis=1)
    got = model.tether_rates(p, q, v, omega, vs, PARAMS.com_above_joint_m)
    assert got.shape == (3, 300)
    err = np.abs(got - expected)
    # central differences with h = 1e-5: truncation ~1e-10, rounding ~1e-9
    assert err.max() < 1e-6, err.max()
    # the rates are not trivially small, so the comparison means something
    assert np.median(np.abs(expected)) > 0.05
    single = model.tether_rates(p[:, 9], q[:, 9], v[:, 9], omega[:, 9], vs[:, 9], 0.3)
    np.testing.assert_allclose(single, got[:, 9], atol=1e-15)


def test_tether_rates_each_input_alone():
    # pure platform translation, pure helicopter translation, pure rotation
    rng = np.random.default_rng(4)
    base = random_world(rng)
    zero = np.zeros(3)
    for v, omega, vs in ((zero, zero, base.vs), (base.v, zero, zero), (zero, base.omega, zero)):
        w = dataclasses.replace(base, v=v, omega=omega, vs=vs)
        got = model.tether_rates(w.p(), wxyz(w.rot), v, omega, vs, w.d)
        np.testing.assert_allclose(got, fd_tether_rates(w), atol=1e-7)
    # moving together with the platform changes nothing
    w = dataclasses.replace(base, v=base.vs, omega=zero)
    np.testing.assert_allclose(model.tether_rates(w.p(), wxyz(w.rot), w.v, zero, w.vs, w.d),
                               0.0, atol=1e-14)


# ------------------------------------------------------------------ altimeter (eqs. 49-50)

def random_platform(rng, max_tilt=0.5):
    axis = rng.standard_normal(3)
    axis[2] = 0.0
    tilt = Rotation.from_rotvec(rng.uniform(0.0, max_tilt) * axis / np.linalg.norm(axis))
    return Rotation.from_euler('z', rng.uniform(-np.pi, np.pi)) * tilt


def altimeter_truth(ps, ph, rot, rot_s):
    pa = ph + rot.apply(PARAMS.altimeter_from_joint_m)
    n = rot_s.apply(E3)
    # height of the platform plane through PS (normal n) under PA's horizontal position
    z_plane = ps[2] - (n[0] * (pa[0] - ps[0]) + n[1] * (pa[1] - ps[1])) / n[2]
    return pa[2] - z_plane, pa


def test_altimeter_range_matches_vertical_line_plane_intersection():
    rng = np.random.default_rng(5)
    cases = []
    for _ in range(200):
        w = random_world(rng)
        rot_s = random_platform(rng)
        ps, ph, rot = w.at(0.0)
        truth, pa = altimeter_truth(ps, ph, rot, rot_s)
        # eq. 49 solved literally as a 3×3 system, a second oracle
        s1, s2 = rot_s.apply([1.0, 0.0, 0.0]), rot_s.apply([0.0, 1.0, 0.0])
        solved = np.linalg.solve(np.column_stack((s1, s2, E3)), pa - ps)[2]
        assert abs(solved - truth) < 1e-9
        cases.append((w.p(), wxyz(rot), wxyz(rot_s), truth))
    p, q, qs, truth = (np.array(c).T for c in zip(*cases))
    got = model.altimeter_range(p, q, qs, PARAMS)
    assert got.shape == (200,)
    err = np.abs(got - truth)
    assert err.max() < 1e-10, err.max()
    assert model.altimeter_range(p[:, 0], q[:, 0], qs[:, 0], PARAMS) == pytest.approx(
        truth[0], abs=1e-10)
    # one platform attitude broadcast over many helicopter states
    got_one = model.altimeter_range(p, q, qs[:, 0], PARAMS)
    assert got_one[0] == pytest.approx(truth[0], abs=1e-10)


def test_altimeter_level_platform_is_height_difference():
    rng = np.random.default_rng(6)
    w = random_world(rng)
    ps, ph, rot = w.at(0.0)
    pa = ph + rot.apply(PARAMS.altimeter_from_joint_m)
    got = model.altimeter_range(w.p(), wxyz(rot), [1.0, 0.0, 0.0, 0.0], PARAMS)
    assert got == pytest.approx(pa[2] - ps[2], abs=1e-12)


# --------------------------------------------------------------- magnetometer (eqs. 51-52)

def test_magnetometer_direction_matches_scipy():
    rng = np.random.default_rng(7)
    rot = Rotation.random(40, random_state=rng)
    bm = rng.normal(0.0, 2e-6, (3, 40))
    nm = rng.normal(0.0, 0.4e-6, (3, 40))
    b = rot.inv().apply(B0).T + bm + nm
    expected = b / np.linalg.norm(b, axis=0)
    got = model.magnetometer_direction(wxyz(rot), bm, B0, nm)
    np.testing.assert_allclose(got, expected, atol=1e-15)
    np.testing.assert_allclose(model.magnetometer_direction(wxyz(rot[0]), bm[:, 0], B0,
                                                            nm[:, 0]), expected[:, 0],
                               atol=1e-15)
    no_noise = rot.inv().apply(B0).T + bm
    np.testing.assert_allclose(model.magnetometer_direction(wxyz(rot), bm, B0),
                               no_noise / np.linalg.norm(no_noise, axis=0), atol=1e-15)


# -------------------------------------------------------------------- lever arm (eq. 40)

def test_imu_lever_arm_matches_cross_products():
    rng = np.random.default_rng(8)
    w, w_dot = rng.normal(0, 2, (3, 25)), rng.normal(0, 5, (3, 25))
    r = PARAMS.imu_from_com_m
    expected = np.cross(w_dot.T, r) + np.cross(w.T, np.cross(w.T, r))
    np.testing.assert_allclose(model.imu_lever_arm_acceleration(w, w_dot, r), expected.T,
                               atol=1e-14)
    np.testing.assert_allclose(model.imu_lever_arm_acceleration(w[:, 0], w_dot[:, 0], r),
                               expected[0], atol=1e-14)


def test_imu_lever_arm_is_the_second_derivative_of_the_imu_position():
    # rotation about a fixed body axis u with rate ω(t) = ω0 + α t: R(t) = R0 Rot(u, θ(t))
    rng = np.random.default_rng(9)
    u = rng.standard_normal(3)
    u /= np.linalg.norm(u)
    w0, alpha, r0 = 1.7, -3.0, Rotation.random(random_state=rng)
    r_imu = PARAMS.imu_from_com_m

    def imu_position(t):
        return (r0 * Rotation.from_rotvec(u * (w0 * t + 0.5 * alpha * t * t))).apply(r_imu)

    h = 1e-4
    acc_n = (imu_position(h) - 2 * imu_position(0.0) + imu_position(-h)) / h ** 2
    got = model.imu_lever_arm_acceleration(w0 * u, alpha * u, r_imu)
    np.testing.assert_allclose(got, r0.inv().apply(acc_n), atol=1e-6)


# ----------------------------------------------------------------- process model f

def process_input(accel, gyro, gyro_prev=None, dt=0.01, vs=(0, 0, 0), qs=(1, 0, 0, 0)):
    return ProcessInput(accel_m_s2=accel, gyro_rad_s=gyro,
                        gyro_prev_rad_s=gyro if gyro_prev is None else gyro_prev, dt_s=dt,
                        platform_velocity_enu_m_s=vs, platform_quat=qs)


def test_hover_at_rest_stays_put():
    x = state([0.0, 0.0, 10.0], [1.0, 0.0, 0.0, 0.0])
    u = process_input([0.0, 0.0, G], [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(MODEL.f(x, None, u), x)
    np.testing.assert_array_equal(MODEL.f(x, np.zeros(NV), u), x)


def test_tilted_rest_with_biases_stays_put():
    # a still helicopter at any attitude: the accelerometer reads Rᵀ [0, 0, g] + ba and the
    # gyro reads bg; the tether hangs at whatever angles that attitude gives
    rng = np.random.default_rng(10)
    for _ in range(20):
        w = random_world(rng)
        ba, bg, bm = rng.normal(0, 0.1, 3), rng.normal(0, 0.01, 3), rng.normal(0, 1e-6, 3)
        x = state(w.p(), wxyz(w.rot), ba=ba, bg=bg, bm=bm)
        u = process_input(w.rot.inv().apply([0.0, 0.0, G]) + ba, bg)
        np.testing.assert_allclose(MODEL.f(x, None, u), x, rtol=0, atol=1e-13)


def test_velocity_update_with_rotation_lever_arm_and_biases():
    # true inertial acceleration a_N of HO, body rate ω, angular acceleration α; the IMU
    # at r reads Rᵀ (a_N + g n3) + α × r + ω × (ω × r) + ba (eqs. 34, 40, 41)
    rng = np.random.default_rng(11)
    dt = 0.01
    r = PARAMS.imu_from_com_m
    for _ in range(20):
        w = random_world(rng)
        a_n, alpha = rng.normal(0, 2, 3), rng.normal(0, 3, 3)
        ba, bg = rng.normal(0, 0.1, 3), rng.normal(0, 0.01, 3)
        reading = (w.rot.inv().apply(a_n + [0.0, 0.0, G]) + np.cross(alpha, r)
                   + np.cross(w.omega, np.cross(w.omega, r)) + ba)
        u = process_input(reading, w.omega + bg, w.omega - alpha * dt + bg, dt=dt)
        x = state(w.p(), wxyz(w.rot), v=w.v, ba=ba, bg=bg)
        np.testing.assert_allclose(MODEL.f(x, None, u)[V], w.v + a_n * dt, atol=1e-13)


def test_quaternion_part_of_f_matches_scipy():
    rng = np.random.default_rng(12)
    dt = 0.01
    for _ in range(20):
        rot = Rotation.random(random_state=rng)
        gyro, bg = rng.normal(0, 1, 3), rng.normal(0, 0.02, 3)
        ng = rng.normal(0, 1e-3, 3)
        x = state([0.1, -0.2, 8.0], wxyz(rot), bg=bg)
        noise = np.zeros(NV)
        noise[NG] = ng
        got = MODEL.f(x, noise, process_input([0, 0, G], gyro, dt=dt))[Q]
        # eq. 42: ω̃ = ω - bg - ng, ng = V_ng / √dt
        expected = wxyz(rot * Rotation.from_rotvec((gyro - bg - ng / np.sqrt(dt)) * dt))
        if expected @ got < 0:
            expected = -expected
        np.testing.assert_allclose(got, expected, atol=1e-15)


def test_quaternion_of_f_over_many_steps_follows_the_body_rate():
    # 1000 steps of a constant body rate end exactly where scipy's rotation says
    rot = Rotation.from_euler('XYZ', [0.1, -0.3, 2.0])
    omega = np.array([0.3, -0.2, 0.5])
    x = state([0.0, 0.0, 10.0], wxyz(rot))
    u = process_input(rot.inv().apply([0, 0, G]), omega, dt=0.01)
    for _ in range(1000):
        x = MODEL.f(x, None, u)
    expected = wxyz(rot * Rotation.from_rotvec(omega * 10.0))
    assert min(np.abs(x[Q] - expected).max(), np.abs(x[Q] + expected).max()) < 1e-12
    assert abs(np.linalg.norm(x[Q]) - 1.0) < 1e-13


def test_tether_part_of_f_converges_to_the_true_motion():
    # forward Euler (eq. 44): one step's error is O(dt²)
    rng = np.random.default_rng(13)
    for _ in range(10):
        w = random_world(rng)
        bg = rng.normal(0, 0.01, 3)
        x = state(w.p(), wxyz(w.rot), v=w.v, bg=bg)
        errors = []
        for dt in (1e-3, 5e-4):
            u = process_input([0, 0, G], w.omega + bg, dt=dt, vs=w.vs)
            diff = MODEL.f(x, None, u)[P] - w.p(dt)
            diff[0] = wrap(diff[0])
            errors.append(np.abs(diff).max())
        assert errors[0] < 1e-3
        assert 3.0 < errors[0] / errors[1] < 5.0, errors


def test_process_noise_is_a_density():
    dt = 0.01
    density = 400e-6 * G                         # 400 µg/√Hz in m/s²/√Hz
    x = state([0.0, 0.0, 10.0], [1.0, 0.0, 0.0, 0.0])
    u = process_input([0.0, 0.0, G], [0.0, 0.0, 0.0], dt=dt)
    # one column, exact: Δv = -(density / √dt) dt = -density √dt
    noise = np.zeros(NV)
    noise[NA] = [density, 0.0, 0.0]
    np.testing.assert_allclose(MODEL.f(x, noise, u)[V], [-density * np.sqrt(dt), 0, 0],
                               rtol=1e-13)
    # sampled: the spread of v after one step is density √dt; per-sample accel 0.0392 m/s²
    rng = np.random.default_rng(14)
    m = 40000
    noise = np.zeros((NV, m))
    noise[NA] = rng.normal(0.0, density, (3, m))
    out = MODEL.f(np.tile(x[:, None], m), noise, u)
    spread = out[V].std(axis=1)
    np.testing.assert_allclose(spread, density * np.sqrt(dt), rtol=0.02)
    np.testing.assert_allclose(spread / dt, 0.0392, rtol=0.02)
    # the same noise sigma points at another dt scale as √dt (Sv does not depend on dt)
    u_fast = process_input([0, 0, G], [0, 0, 0], dt=0.0025)
    out_fast = MODEL.f(np.tile(x[:, None], m), noise, u_fast)
    np.testing.assert_allclose(out_fast[V].std(axis=1) / spread, 0.5, rtol=1e-10)


def test_gyro_and_bias_noise_scaling():
    dt = 0.02
    x = state([0.0, 0.0, 10.0], [1.0, 0.0, 0.0, 0.0], ba=[0.1, 0, 0], bg=[0, 0.01, 0],
              bm=[0, 0, 1e-6])
    u = process_input([0.1, 0.0, G], [0.0, 0.01, 0.0], dt=dt)
    noise = np.zeros(NV)
    noise[NG] = [0.0, 0.0, 1e-3]
    noise[NBA] = [1e-4, 2e-4, 3e-4]
    noise[NBG] = [4e-5, 5e-5, 6e-5]
    noise[NBM] = [1e-9, 2e-9, 3e-9]
    out = MODEL.f(x, noise, u)
    # yaw turns by -ng dt = -(1e-3 / √dt) dt
    angle = Rotation.from_quat(out[Q][[1, 2, 3, 0]]).as_rotvec()
    np.testing.assert_allclose(angle, [0.0, 0.0, -1e-3 * np.sqrt(dt)], atol=1e-16)
    for sl, nsl in ((BA, NBA), (BG, NBG), (BM, NBM)):
        np.testing.assert_allclose(out[sl], x[sl] + noise[nsl] * np.sqrt(dt), rtol=1e-14)


def random_states(m, seed):
    rng = np.random.default_rng(seed)
    worlds = [random_world(rng) for _ in range(m)]
    x = np.zeros((NX, m))
    x[P] = np.stack([w.p() for w in worlds], axis=1)
    x[V] = np.stack([w.v for w in worlds], axis=1)
    x[Q] = np.stack([wxyz(w.rot) for w in worlds], axis=1) * rng.uniform(0.9, 1.1, m)
    x[BA] = rng.normal(0, 0.1, (3, m))
    x[BG] = rng.normal(0, 0.01, (3, m))
    x[BM] = rng.normal(0, 1e-6, (3, m))
    return x, rng


def step_input(altimeter=True, magnetometer=True):
    rng = np.random.default_rng(99)
    qs = wxyz(random_platform(rng))
    return StepInput(
        process_input(rng.normal(0, 1, 3) + [0, 0, G], rng.normal(0, 0.5, 3),
                      rng.normal(0, 0.5, 3), dt=0.01, vs=rng.normal(0, 1, 3), qs=qs),
        MeasurementInput(altimeter=altimeter, magnetometer=magnetometer, platform_quat=qs))


def test_f_vectorised_equals_column_by_column():
    x, rng = random_states(81, 15)
    noise = rng.normal(0, 1e-2, (NV, 81))
    u = step_input()
    out = MODEL.f(x, noise, u)
    assert out.shape == (NX, 81)
    for k in range(81):
        np.testing.assert_allclose(out[:, k], MODEL.f(x[:, k], noise[:, k], u), rtol=1e-14,
                                   atol=1e-15)


def test_f_uses_the_direction_of_non_unit_sigma_point_quaternions():
    x, rng = random_states(10, 16)
    u = step_input()
    unit = x.copy()
    unit[Q] /= np.linalg.norm(x[Q], axis=0)
    out, out_unit = MODEL.f(x, None, u), MODEL.f(unit, None, u)
    np.testing.assert_allclose(np.delete(out, np.r_[Q], axis=0),
                               np.delete(out_unit, np.r_[Q], axis=0), atol=1e-12)
    # the propagated quaternion keeps each column's norm
    np.testing.assert_allclose(np.linalg.norm(out[Q], axis=0), np.linalg.norm(x[Q], axis=0),
                               rtol=1e-14)
    np.testing.assert_allclose(out[Q] / np.linalg.norm(out[Q], axis=0), out_unit[Q],
                               atol=1e-15)
    np.testing.assert_allclose(MODEL.h(x, None, u), MODEL.h(unit, None, u), atol=1e-13)


def test_f_accepts_step_input_or_process_input():
    x, _ = random_states(5, 17)
    u = step_input()
    np.testing.assert_array_equal(MODEL.f(x, None, u), MODEL.f(x, None, u.process))
    np.testing.assert_array_equal(MODEL.h(x, None, u), MODEL.h(x, None, u.measurement))


# --------------------------------------------------------------- observation model h

@pytest.mark.parametrize('altimeter, magnetometer, rows', [(False, False, 2), (True, False, 3),
                                                           (False, True, 5), (True, True, 6)])
def test_h_rows_and_shapes(altimeter, magnetometer, rows):
    x, rng = random_states(7, 18)
    noise = rng.normal(0, 1e-3, (NN, 7)) * [[1], [1], [1], [1e-3], [1e-3], [1e-3]]
    u = step_input(altimeter, magnetometer)
    y = MODEL.h(x, noise, u)
    assert y.shape == (rows, 7) and u.measurement.size == rows
    assert MODEL.h(x[:, 0], noise[:, 0], u).shape == (rows,)
    np.testing.assert_array_equal(y[0], x[0] + noise[0])         # eq. 47
    np.testing.assert_array_equal(y[1], x[1] + noise[1])         # eq. 48
    unit_q = x[Q] / np.linalg.norm(x[Q], axis=0)
    rot = Rotation.from_quat(unit_q[[1, 2, 3, 0]].T)
    row = 2
    if altimeter:
        rot_s = Rotation.from_quat(u.measurement.platform_quat[[1, 2, 3, 0]])
        for k in range(7):
            ps = np.zeros(3)
            c3_h = Rotation.from_euler('XY', x[:2, k]).apply(E3)
            ph = ps + x[2, k] * rot[k].apply(c3_h)
            truth, _ = altimeter_truth(ps, ph, rot[k], rot_s)
            assert y[row, k] == pytest.approx(truth + noise[2, k], abs=1e-10)
        row += 1
    if magnetometer:
        b = rot.inv().apply(B0).T + x[BM] + noise[3:]             # eq. 51, noise before
        np.testing.assert_allclose(y[row:], b / np.linalg.norm(b, axis=0), atol=1e-14)


def test_h_ignores_the_noise_of_absent_sensors():
    x, rng = random_states(4, 19)
    noise = np.zeros((NN, 4))
    u = step_input(altimeter=False, magnetometer=True)
    base = MODEL.h(x, noise, u)
    noise[2] = 5.0                                              # altimeter noise
    np.testing.assert_array_equal(MODEL.h(x, noise, u), base)
    u = step_input(altimeter=True, magnetometer=False)
    base = MODEL.h(x, noise, u)
    noise[3:] = 1e-6                                            # magnetometer noise
    np.testing.assert_array_equal(MODEL.h(x, noise, u), base)


def test_h_vectorised_equals_column_by_column():
    x, rng = random_states(81, 20)
    noise = rng.normal(0, 1e-3, (NN, 81)) * [[1], [1], [1], [1e-3], [1e-3], [1e-3]]
    for alt, mag in ((False, False), (True, True), (True, False), (False, True)):
        u = step_input(alt, mag)
        y = MODEL.h(x, noise, u)
        for k in range(81):
            np.testing.assert_allclose(y[:, k], MODEL.h(x[:, k], noise[:, k], u),
                                       rtol=1e-14, atol=1e-15)


# ----------------------------------------------------------------- inputs and parameters

def test_parameters_are_validated_and_frozen():
    good = {'com_above_joint_m': 0.3, 'imu_from_com_m': [0, 0, 0.1],
            'altimeter_from_joint_m': [0.2, 0, 0], 'gravity_m_s2': G, 'earth_field_enu_T': B0}
    for key, bad in (('imu_from_com_m', [0, 0]), ('altimeter_from_joint_m', [[0, 0, 0]]),
                     ('gravity_m_s2', -9.8), ('earth_field_enu_T', [0, 0, 0]),
                     ('earth_field_enu_T', [0, 27e3, -34e3]),   # nT, not T
                     ('com_above_joint_m', np.nan)):
        with pytest.raises(ValueError, match=key):
            ModelParameters(**{**good, key: bad})
    params = ModelParameters(**good)
    with pytest.raises(dataclasses.FrozenInstanceError):
        params.gravity_m_s2 = 1.0
    # validated copies, not the caller's lists
    assert isinstance(params.imu_from_com_m, np.ndarray)
    assert params.imu_from_com_m.dtype == float
    with pytest.raises(TypeError):
        TetheredHelicopterModel(good)


def test_inputs_are_validated():
    with pytest.raises(ValueError, match='dt_s'):
        process_input([0, 0, G], [0, 0, 0], dt=0.0)
    with pytest.raises(ValueError, match='accel_m_s2'):
        process_input([0, G], [0, 0, 0])
    with pytest.raises(ValueError, match='platform_quat'):
        MeasurementInput(platform_quat=[0, 0, 0, 0])
    u = process_input([0, 0, G], [0, 0, 0], qs=[2.0, 0, 0, 0])
    np.testing.assert_array_equal(u.platform_quat, [1.0, 0, 0, 0])
    with pytest.raises(ValueError, match=r'\(19,\)'):
        MODEL.f(np.zeros(18), None, u)
    with pytest.raises(ValueError, match='process_noise'):
        MODEL.f(state([0, 0, 10], [1, 0, 0, 0]), np.zeros(6), u)
