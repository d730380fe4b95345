"""Sensor timing in the simulator: phase, jitter, delivery delay and drops; bags and sim_node."""

import math
import subprocess
import sys
import time

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from scipy.interpolate import CubicHermiteSpline

from tethered_ukf import bag
from tethered_ukf.cli import main
from tethered_ukf.config import ConfigError, default_config_path
from tethered_ukf.sim.parameters import load_sim_parameters, SIM_PARAMS, TIMED_SENSORS
from tethered_ukf.sim.scenario import Scenario
from tethered_ukf.sim.simulator import Simulation

EPOCH_NS = 1000 * 10 ** 9
PERIOD_NS = {'imu': 10 ** 7, 'encoders': 10 ** 7, 'magnetometer': 10 ** 8,
             'altimeter': 10 ** 8, 'platform': 10 ** 7}
REALISTIC = default_config_path('sim_realistic_timing.yaml')


def run(duration_s=8.0, ideal=True, seed=None, scenario='experiment1', **overrides):
    sim = Simulation(load_sim_parameters(None, overrides),
                     Scenario.load(scenario, {'duration_s': duration_s}),
                     ideal_sensors=ideal, seed=seed)
    return sim, sim.run()


def test_every_sensor_has_timing_parameters_all_off_by_default():
    names = {s.name: s for s in SIM_PARAMS if s.name.startswith('timing.')}
    for sensor in TIMED_SENSORS:
        for suffix in ('jitter_s', 'delay_s', 'delay_jitter_s', 'drop_probability'):
            assert names.pop(f'timing.{sensor}.{suffix}').default == 0.0
        if sensor != 'imu':                          # the IMU is the grid: no phase
            assert names.pop(f'timing.{sensor}.phase_s').default == 0.0
    assert names == {}
    assert load_sim_parameters()['timing.encoders.delay_s'] == 0.0   # config/sim.yaml


def test_without_timing_every_stamp_is_on_the_grid_and_logged_at_once():
    sim, data = run(duration_s=2.0, ideal=False)
    assert sim.scheduled == ()
    for sensor in TIMED_SENSORS:
        r = data.readings[sensor]
        expected = EPOCH_NS + PERIOD_NS[sensor] * np.arange(200 * 10 ** 7 // PERIOD_NS[sensor])
        np.testing.assert_array_equal(r.stamp_ns, expected, err_msg=sensor)
        np.testing.assert_array_equal(r.stamp_ns, data.stamp_ns[r.rows], err_msg=sensor)
        np.testing.assert_array_equal(r.delivery_ns, r.stamp_ns, err_msg=sensor)


@pytest.mark.parametrize('option, value, message', [
    ('timing.encoders.phase_s', 0.01, "must be below the sensor's period 0.01 s"),
    ('timing.magnetometer.jitter_s', 0.05, "below half the sensor's period (0.05 s)"),
    ('timing.encoders.delay_jitter_s', 0.001, 'must not exceed delay_s = 0 s'),
    ('timing.altimeter.drop_probability', 1.0, 'allowed: float in [0, 0.99]'),
    ('timing.imu.delay_s', -0.01, 'allowed: float in [0, 10] s'),
])
def test_timing_that_does_not_fit_is_refused_with_the_reason(option, value, message):
    with pytest.raises(ConfigError) as error:
        load_sim_parameters(None, {option: value})
    assert option in str(error.value) and message in str(error.value)


def test_simulate_refuses_a_bad_timing_in_one_line(tmp_path, capsys):
    assert main(['simulate', '--quiet', '--out', str(tmp_path / 'x'),
                 '--set', 'timing.encoders.jitter_s=0.006']) == 2
    err = capsys.readouterr().err
    assert 'timing.encoders.jitter_s = 0.006 s must be below half' in err
    assert 'Traceback' not in err and not (tmp_path / 'x').exists()
    # The timing file is a simulator parameter file, not a scenario.
    assert main(['simulate', '--quiet', '--out', str(tmp_path / 'y'),
                 '--scenario', 'nope']) == 2
    err = capsys.readouterr().err
    assert '(experiment1, experiment2, hard_fast_moves, hard_gusts, hover)' in err
    assert 'sim_realistic_timing' not in err and 'hard_vibration' not in err


def test_phase_and_jitter_move_the_stamps_and_the_values_are_the_truth_at_the_stamp():
    jitter = 0.0005
    sim, data = run(**{'timing.encoders.phase_s': 0.002, 'timing.encoders.jitter_s': jitter,
                       'timing.magnetometer.phase_s': 0.003,
                       'timing.magnetometer.jitter_s': jitter,
                       'timing.altimeter.phase_s': 0.007, 'timing.imu.jitter_s': jitter})
    assert set(sim.scheduled) == {'imu', 'encoders', 'magnetometer', 'altimeter'}
    for sensor, phase, half_width in (('encoders', 2e-3, jitter), ('magnetometer', 3e-3, jitter),
                                      ('altimeter', 7e-3, 0.0), ('imu', 0.0, jitter)):
        r = data.readings[sensor]
        n = 8 * 10 ** 9 // PERIOD_NS[sensor]
        assert len(r.stamp_ns) == n, sensor
        offset_s = (r.stamp_ns - EPOCH_NS - PERIOD_NS[sensor] * np.arange(n)) * 1e-9
        if sensor == 'imu':
            offset_s = offset_s[1:]            # the first sample cannot precede the run
        std = half_width / math.sqrt(3.0)      # of U(-w, w)
        assert abs(offset_s.mean() - phase) <= 4 * std / math.sqrt(n) + 1e-9, sensor
        assert np.abs(offset_s - phase).max() <= half_width + 1e-9, sensor
        if half_width:
            assert offset_s.std() == pytest.approx(std, rel=6 / math.sqrt(2 * n)), sensor
            assert np.abs(offset_s - phase).max() > 0.9 * half_width, sensor
        np.testing.assert_array_equal(r.delivery_ns, r.stamp_ns)

    # Ideal sensors read the truth at their stamps; the truth between the 100 Hz ticks is
    # a cubic Hermite of the recorded truth and its derivative (error ~1e-9 here).
    t = (data.stamp_ns - EPOCH_NS) * 1e-9
    enc = data.readings['encoders']
    at_stamp = (enc.stamp_ns - EPOCH_NS) * 1e-9
    for column, angle, rate in ((0, data.tether.q1_rad, data.tether.q1_rate_rad_s),
                                (1, data.tether.q2_rad, data.tether.q2_rate_rad_s)):
        truth = CubicHermiteSpline(t, angle, rate)(at_stamp)
        assert np.abs(enc.values[:, column] - truth).max() < 1e-6
    # ... which is not the truth at the grid instant: the test could see a wrong stamp.
    assert np.abs(enc.values[:, 0] - data.tether.q1_rad[enc.rows]).max() > 2e-5
    imu = data.readings['imu']
    rates = CubicHermiteSpline(t, data.rates_rad_s, data.angular_acceleration_rad_s2)(
        (imu.stamp_ns - EPOCH_NS) * 1e-9)
    assert np.abs(imu.values[:, :3] - rates).max() < 1e-6
    assert np.abs(imu.values[:, :3] - data.rates_rad_s[imu.rows]).max() > 1e-3


def test_timing_changes_no_noise_draw():
    # Same seed, noisy sensors: sample k reads truth + the same noise with or without
    # timing (noise = noisy - ideal reading at the same instants).
    timing = {'timing.encoders.phase_s': 0.002, 'timing.encoders.jitter_s': 0.0005,
              'timing.encoders.drop_probability': 0.0}
    noise = []
    for overrides in ({}, timing):
        _, noisy = run(duration_s=2.0, ideal=False, **overrides)
        _, ideal = run(duration_s=2.0, ideal=True, **overrides)
        noise.append(noisy.readings['encoders'].values - ideal.readings['encoders'].values)
    np.testing.assert_allclose(noise[1], noise[0], rtol=0, atol=1e-12)
    assert np.abs(noise[0]).max() > 1e-4


def test_drops_match_their_probability_and_are_deterministic_per_seed():
    drop = {'timing.encoders.drop_probability': 0.2, 'timing.imu.drop_probability': 0.05}
    sim, data = run(duration_s=10.0, ideal=False, scenario='hover', **drop)
    _, again = run(duration_s=10.0, ideal=False, scenario='hover', **drop)
    _, other = run(duration_s=10.0, ideal=False, scenario='hover', seed=2, **drop)
    _, full = run(duration_s=10.0, ideal=False, scenario='hover')
    for sensor, p in (('encoders', 0.2), ('imu', 0.05)):
        n = sim.stream_count(sensor)
        assert n == 1000
        kept = data.readings[sensor].stamp_ns
        dropped = 1.0 - len(kept) / n
        assert abs(dropped - p) < 4.0 * math.sqrt(p * (1 - p) / n), (sensor, dropped)
        np.testing.assert_array_equal(again.readings[sensor].stamp_ns, kept)
        assert not np.array_equal(other.readings[sensor].stamp_ns[:len(kept)], kept)
        # The kept samples read exactly what they read without drops.
        index = np.searchsorted(full.readings[sensor].stamp_ns, kept)
        np.testing.assert_array_equal(full.readings[sensor].stamp_ns[index], kept)
        np.testing.assert_array_equal(full.readings[sensor].values[index],
                                      data.readings[sensor].values)
    assert len(data.readings['magnetometer'].stamp_ns) == 100      # not dropping


def read_mcap(path):
    """Decode an MCAP file with mcap_ros2 alone, in file order: (topic, log, stamp)."""
    with open(path, 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        return [(c.topic, m.log_time, ros.header.stamp.sec * 10 ** 9 + ros.header.stamp.nanosec)
                for _, c, m, ros in reader.iter_decoded_messages(log_time_order=False)
                if hasattr(ros, 'header')]


def test_realistic_timing_bag_delays_the_aiding_sensors_behind_newer_imu_samples(
        tmp_path, short_scenario, capsys):
    out = tmp_path / 'late'
    assert main(['simulate', '--scenario', str(short_scenario('experiment1', 4.0)),
                 '--config', str(REALISTIC), '--set', 'timing.altimeter.delay_jitter_s=0.005',
                 '--out', str(out)]) == 0
    assert '/magnetic_field' in capsys.readouterr().out
    delay_ms = {'/imu/data': (0, 0), '/tether/joint_states': (1, 0),
                '/magnetic_field': (30, 0), '/altimeter': (40, 5), '/platform/odom': (0, 0),
                '/sim/truth/odom': (0, 0), '/sim/truth/tether': (0, 0)}
    with bag.BagReader(out) as reader:
        assert 'timing.magnetometer.delay_s: 0.03' in (
            reader.custom_data['tethered_ukf.sim.parameters'])
        for topic, (delay, spread) in delay_ms.items():
            arrays = reader.arrays(topic)
            late_ms = (arrays.log_time_ns - arrays.stamp_ns) * 1e-6
            assert np.abs(late_ms - delay).max() <= spread + 1e-6, topic
            assert (np.diff(arrays.stamp_ns) > 0).all(), topic
        late_ms = (lambda a: (a.log_time_ns - a.stamp_ns) * 1e-6)(reader.arrays('altimeter'))
        assert late_ms.std() == pytest.approx(5 / math.sqrt(3), rel=0.5)
        enc = reader.arrays('tether/joint_states')
        phase_ms = ((enc.stamp_ns - EPOCH_NS) % 10 ** 7) * 1e-6
        assert abs(phase_ms.mean() - 2.0) < 0.05 and np.abs(phase_ms - 2.0).max() <= 0.5
        assert 380 <= len(enc) <= 400                # 0.2 % drops
        order = [(t, log) for t, log, _ in reader.records(['imu/data', 'magnetic_field'])]
        mag = reader.arrays('magnetic_field')
        imu = reader.arrays('imu/data')
    # Log-time order, as rosbag2 readers deliver it: each magnetometer sample (3 ms after
    # its IMU tick, 30 ms late) comes after the three IMU samples taken meanwhile.
    logs = [log for _, log in order]
    assert logs == sorted(logs)
    imu_stamps = iter(imu.stamp_ns.tolist())
    stamp_of = {('/magnetic_field', int(log)): int(s)
                for log, s in zip(mag.log_time_ns, mag.stamp_ns)}
    seen = []
    newer_before = []
    for topic, log in order:
        if topic == '/imu/data':
            seen.append(next(imu_stamps))
        else:
            stamp = stamp_of[(topic, log)]
            newer_before.append(sum(s > stamp for s in seen))
    assert len(newer_before) == len(mag) >= 38 and set(newer_before) == {3}

    # The mcap library alone, in the file's own order: the same log times and stamps.
    rows = read_mcap(next(out.glob('*.mcap')))
    logs = [log for _, log, _ in rows]
    assert logs == sorted(logs)
    mag_rows = [(log, stamp) for topic, log, stamp in rows if topic == '/magnetic_field']
    np.testing.assert_array_equal(np.array(mag_rows), np.column_stack([mag.log_time_ns,
                                                                       mag.stamp_ns]))
    assert {log - stamp for log, stamp in mag_rows} == {30 * 10 ** 6}
    i = next(k for k, row in enumerate(rows) if row[0] == '/magnetic_field')
    imu_before = [stamp for topic, _, stamp in rows[:i] if topic == '/imu/data']
    assert sum(stamp > rows[i][2] for stamp in imu_before) == 3


@pytest.mark.ros
def test_sim_node_publishes_a_delayed_magnetometer_after_newer_imu_messages(short_scenario):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data, QoSProfile
    from sensor_msgs.msg import Imu, MagneticField

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('sim_timing_test_listener', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    qos = QoSProfile(depth=500, reliability=qos_profile_sensor_data.reliability)
    arrivals = []          # (topic, stamp ns) in the order the callbacks ran

    def record(topic):
        return lambda msg: arrivals.append(
            (topic, msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec))
    # The magnetometer subscription first: if both are pending it is taken first, which
    # works against the order this test expects.
    node.create_subscription(MagneticField, '/magnetic_field', record('mag'), qos)
    node.create_subscription(Imu, '/imu/data', record('imu'), qos)
    process = subprocess.Popen(
        [sys.executable, '-m', 'tethered_ukf.nodes.sim_node', '--ros-args',
         '-p', f'scenario:={short_scenario("experiment1", 2.0)}',
         # at half real time: this listener must take each message before the next
         # arrives to see their order, on a loaded machine too (the order, not the pace,
         # is what is asserted)
         '-p', 'real_time_factor:=0.5', '-p', 'wait_for_subscribers:=1',
         '-p', 'timing.magnetometer.delay_s:=0.05'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + 60.0
        while process.poll() is None and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.02)
        end = time.monotonic() + 2.0               # the last messages in flight
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.02)
        _, err = process.communicate(timeout=10.0)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    assert process.returncode == 0, err
    mags = [(i, stamp) for i, (topic, stamp) in enumerate(arrivals) if topic == 'mag']
    assert len(mags) >= 15, len(mags)                # 20 published; a few early losses
    # Stamps stay on the grid (only the delivery is late) ...
    assert all((stamp - EPOCH_NS) % 10 ** 8 == 0 for _, stamp in mags)
    # ... and 50 ms late, each comes after the (up to five) IMU messages taken meanwhile.
    newer = [sum(1 for topic, s in arrivals[:i] if topic == 'imu' and s > stamp)
             for i, stamp in mags]
    assert sum(n >= 3 for n in newer) >= 0.8 * len(newer), newer
