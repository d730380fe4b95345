"""The harder scenarios of issue 13: shipped files and the table's command."""

import math

import numpy as np
import pytest

from tethered_ukf.commands import scenarios as hard_scenarios
from tethered_ukf.config import default_config_path
from tethered_ukf.estimator import EstimatorSettings
from tethered_ukf.sim.parameters import load_sim_parameters
from tethered_ukf.sim.scenario import Scenario


def test_the_hard_scenarios_differ_from_experiment_1_where_they_say():
    names = ('experiment1', 'hard_gusts', 'hard_fast_moves')
    base, gusts, fast = (Scenario.load(n) for n in names)
    assert gusts.wind_gust_std_m_s.tolist() == [2.0, 2.0, 0.7]
    assert gusts.wind_mean_m_s.tolist() == [4.0, 1.5, 0.0]
    assert gusts.platform.step_duration_s == base.platform.step_duration_s == 2.0
    assert fast.platform.step_duration_s == 0.5
    assert fast.duration_s == base.duration_s == 50.0
    # the 2 m move's peak acceleration, 10 / sqrt(3) d / T^2: 46 m/s^2 against 2.9
    t = np.linspace(5.0, 5.5, 501)
    accel = np.linalg.norm(fast.platform.sample(t).acceleration_m_s2, axis=1)
    assert accel.max() == pytest.approx(10 / math.sqrt(3) * 2 / 0.25, rel=1e-3)
    # the deck rolls 3 deg: 3.8 deg/s at the peak
    t = np.linspace(0.0, 10.0, 10001)
    rates = np.degrees(np.abs(fast.platform.sample(t).angular_velocity_rad_s))
    assert rates[:, 0].max() == pytest.approx(2 * math.pi * 3.0 / 5.0, rel=1e-3)


def test_the_overlays_change_only_their_own_parameters():
    plain = load_sim_parameters()
    for name, prefix in (('hard_vibration.yaml', 'vibration.'),
                         ('hard_platform_odometry_noise.yaml', 'noise.platform_')):
        values = load_sim_parameters(default_config_path(name))
        changed = {k for k in plain if values[k] != plain[k]}
        assert changed and all(k.startswith(prefix) for k in changed), changed
    settings = EstimatorSettings.load(default_config_path('hard_miscalibration.yaml'))
    default = EstimatorSettings.load(None)
    offsets = {k: np.subtract(settings.parameters[k], plain[k])
               for k in ('geometry.imu_from_com_m', 'geometry.altimeter_from_joint_m')}
    # a centimetre or two off the simulated vehicle, every axis
    for k, d in offsets.items():
        assert np.all((np.abs(d) >= 0.0099) & (np.abs(d) <= 0.0201)), (k, d)
    changed = {k for k in default.parameters
               if settings.parameters[k] != default.parameters[k]}
    assert changed == set(offsets)


def test_every_row_has_its_files_and_the_table_its_cells():
    for s in hard_scenarios.SCENARIOS:
        args = hard_scenarios.scenario_arguments(s, 5, 2)
        assert args[:7] == ['evaluate', '--seeds', '5', '--jobs', '2', '--bound', '--json']
        for option, value in zip(args, args[1:]):
            if option in ('--config', '--sim-config'):
                assert default_config_path(value).is_file(), value
    # an override for every row comes after the row's own configuration
    miscalibrated = next(s for s in hard_scenarios.SCENARIOS if 'miscalibration' in s.name)
    args = hard_scenarios.scenario_arguments(miscalibrated, 5, 2, ['noise.adaptive=true'])
    assert args[-2:] == ['--set', 'noise.adaptive=true'] and args.index('--config') < len(args) - 2
    keys = ('q1_deg', 'q2_deg', 'q3_m', 'roll_deg', 'pitch_deg', 'yaw_deg')
    mode = {'rms': {k: {'per_seed': [0.03, 0.04]} for k in keys},
            'bound': {'filtering': dict.fromkeys(keys, 0.03)},
            'efficiency': {k: math.sqrt(0.00125) / 0.03 for k in keys},
            'nees': {'mean': 12.34, 'band95': [15.5, 20.7]}}
    row = hard_scenarios.Scenario('x', (), ('known', 'unknown'))
    lines = hard_scenarios.format_table([(row, {'modes': {'known': mode, 'unknown': mode}},
                                          90.0)]).splitlines()
    assert len(lines) == 4
    # the RMS as the root mean square over the seeds, sqrt((0.03^2 + 0.04^2) / 2)
    assert lines[2] == ('| x | known' + ' | 0.035 / 0.030 (1.18)' * 6
                        + ' | 12.3 [15.5, 20.7] | 1.5 min |')
    assert lines[3].endswith('| 12.3 [15.5, 20.7] |  |')


def test_tethered_ukf_scenarios_refuses_a_filter_that_matches_nothing(capsys):
    from tethered_ukf.cli import main

    assert main(['scenarios', '--only', 'no such scenario']) == 2
    assert "no scenario matches ['no such scenario']" in capsys.readouterr().err
