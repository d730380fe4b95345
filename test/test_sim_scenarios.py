"""The shipped scenarios behave as the paper's experiments (truth side)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tethered_ukf.config import ConfigError
from tethered_ukf.sim.parameters import load_sim_parameters
from tethered_ukf.sim.scenario import Scenario
from tethered_ukf.sim.simulator import Simulation, SimulationError


def run(name, overrides=None):
    sim = Simulation(load_sim_parameters(), Scenario.load(name, overrides), ideal_sensors=True)
    return sim, sim.run()


@pytest.fixture(scope='module')
def experiment1():
    return run('experiment1')


def test_experiment1_keeps_the_helicopter_in_place_while_the_tether_swings(experiment1):
    sim, data = experiment1
    assert sim.n_ticks == 5000 and data.time_s[-1] == pytest.approx(49.99)
    deviation = np.abs(data.position_m - data.position_m[0])
    assert deviation.max() < 0.05                    # hover within 5 cm through the steps
    q1, q2 = np.degrees(data.tether.q1_rad), np.degrees(data.tether.q2_rad)
    # The paper's Fig. 3 shows q1 and q2 within about +-10 deg; the platform moves of
    # 2 m under a 10 m tether (8.5 m after the climb) tilt it by up to ~13 deg.
    assert 7.0 < q1.max() < 15.0 and q1.min() > -3.0
    assert -15.0 < q2.min() < -7.0 and q2.max() < 1.0
    before = data.time_s < 5.0
    assert np.abs(q1[before]).max() < 1e-6 and np.abs(q2[before]).max() < 1e-6
    q3 = data.tether.q3_m
    assert q3[0] == pytest.approx(10.0)
    assert q3[-1] == pytest.approx(np.sqrt(2 ** 2 + 2 ** 2 + 8.0 ** 2), abs=0.05)


def test_experiment1_attitude_leans_against_the_tether_pull(experiment1):
    _, data = experiment1
    euler = np.degrees(Rotation.from_quat(data.quaternion[:, [1, 2, 3, 0]]).as_euler('XYZ'))
    late = data.time_s > 45.0
    # The anchor ended 2 m east and 2 m north: the pull is towards +x and +y, so the
    # helicopter tilts h3 towards -x (pitch < 0) and -y (roll > 0).
    assert euler[late, 0].mean() > 1.0 and euler[late, 1].mean() < -1.0
    assert np.abs(euler[:, :2]).max() < 10.0


def test_experiment2_on_truth_feedback_keeps_the_tether_vertical():
    sim, data = run('experiment2', {'feedback': 'truth'})
    assert sim.n_ticks == 7000
    t = data.time_s
    tilt = np.degrees(np.hypot(data.tether.q1_rad, data.tether.q2_rad))
    # Each 2 m move in 2 s drags the tether off the vertical while the helicopter
    # catches up (the paper's Fig. 5 swings by up to ~10 deg), then it is vertical again.
    assert 5.0 < tilt.max() < 16.0
    for settled in ((t > 14.0) & (t < 15.0), (t > 24.0) & (t < 25.0), t > 40.0):
        assert tilt[settled].max() < 0.1
    assert np.abs(data.tether.q3_m[t > 40.0] - 10.0).max() < 0.01
    late = t > 40.0
    np.testing.assert_allclose(data.position_m[late] - data.platform.position_m[late],
                               np.tile([0.0, 0.0, 10.3], (late.sum(), 1)), atol=0.01)


def test_estimate_feedback_needs_an_estimator():
    with pytest.raises(SimulationError, match=r'truth feedback instead \(feedback: truth\)'):
        Simulation(load_sim_parameters(), Scenario.load('experiment2'))


def test_bad_scenario_values_are_reported():
    with pytest.raises(ConfigError, match="'feedback' = 'guess'"):
        Scenario.load('hover', {'feedback': 'guess'})
