"""Simulator parameters and scenario files: defaults, shipped files, clear errors."""

import math

import pytest

from tethered_ukf.config import (ConfigError, default_config_path, ESTIMATOR_PARAMS,
                                 load_parameters, validate_value)
from tethered_ukf.sim.parameters import (load_scenario_parameters, load_sim_parameters,
                                         resolve_scenario_path, SCENARIO_PARAMS, SIM_PARAMS)
from tethered_ukf.sim.scenario import Scenario, YawReference

# Parameters that describe the same vehicle, sensors and conventions in both schemas.
SHARED = (
    'geometry.com_above_joint_m', 'geometry.imu_from_com_m',
    'geometry.altimeter_from_joint_m', 'geometry.gravity_m_s2',
    'noise.accel_density_ug_rthz', 'noise.gyro_rms_deg_s', 'noise.encoder_rms_deg',
    'noise.altimeter_rms_m', 'noise.magnetometer_rms_ut',
    'wmm.model', 'wmm.latitude_deg', 'wmm.longitude_deg', 'wmm.altitude_m',
    'wmm.decimal_year', 'frames.anchor', 'frames.base_link', 'topics.imu',
    'topics.encoders', 'topics.magnetometer', 'topics.altimeter', 'topics.platform_odom',
    'encoder_joint_names',
)


def write(tmp_path, text, name='scenario.yaml'):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_sim_defaults_equal_the_estimator_defaults():
    sim = load_parameters(SIM_PARAMS, default_config_path('sim.yaml'), 'sim_node')
    est = load_parameters(ESTIMATOR_PARAMS, default_config_path('estimator.yaml'),
                          'estimator_node')
    sim_builtin = load_parameters(SIM_PARAMS, None, 'sim_node')
    for name in SHARED:
        assert sim[name] == est[name], name
        assert sim_builtin[name] == est[name], name
    assert sim['geometry.com_above_joint_m'] == 0.30
    assert sim['geometry.imu_from_com_m'] == [0.05, 0.0, 0.10]
    assert sim['geometry.altimeter_from_joint_m'] == [0.25, 0.0, 0.05]
    assert (sim['wmm.latitude_deg'], sim['wmm.longitude_deg']) == (37.41, -5.99)


def test_shipped_sim_yaml_holds_exactly_the_builtin_defaults():
    assert load_sim_parameters() == load_parameters(SIM_PARAMS, None, 'sim_node')


def test_every_spec_has_a_description_and_a_valid_default():
    for spec in SIM_PARAMS + SCENARIO_PARAMS:
        assert len(spec.description) > 10, spec.name
        assert validate_value(spec, spec.default) == spec.default, spec.name


@pytest.mark.parametrize('name', ['experiment1', 'experiment2', 'hover'])
def test_shipped_scenarios_load(name):
    values = load_scenario_parameters(name)
    assert values['name'] == name
    scenario = Scenario.from_parameters(values)
    assert scenario.tether_length_m == 10.0
    if name != 'hover':
        assert scenario.platform.step_times_s.tolist() == [5.0, 15.0, 25.0]
        assert scenario.platform.step_offsets_m.tolist() == [[2, 0, 0], [0, 2, 0], [0, 0, 2]]
        assert scenario.platform.step_duration_s == 2.0
        assert math.degrees(scenario.yaw_reference(14.9)) == pytest.approx(10.0)
        assert math.degrees(scenario.yaw_reference(30.0)) == pytest.approx(-10.0)


def test_experiment_durations_and_modes():
    e1 = Scenario.load('experiment1')
    e2 = Scenario.load('experiment2')
    assert (e1.duration_s, e1.feedback, e1.reference) == (50.0, 'truth', 'hold_position')
    assert (e2.duration_s, e2.feedback, e2.reference) == (70.0, 'estimate', 'tether_vertical')


def test_scenario_by_path_and_unknown_name(tmp_path):
    path = write(tmp_path, 'scenario:\n  ros__parameters:\n    duration_s: 3.0\n')
    assert resolve_scenario_path(str(path)) == path
    assert load_scenario_parameters(path)['duration_s'] == 3.0
    with pytest.raises(ConfigError, match=r"no scenario 'nope'.*experiment1"):
        resolve_scenario_path('nope')


def test_mismatched_platform_steps_are_rejected_clearly(tmp_path):
    path = write(tmp_path, """scenario:
  ros__parameters:
    platform:
      step_times_s: [1.0, 2.0]
      step_offsets_m: [1.0, 0.0, 0.0, 2.0]
""")
    with pytest.raises(ConfigError, match=r'step_offsets_m has 4 numbers but '
                                          r'platform.step_times_s has 2 times .*6'):
        load_scenario_parameters(path)


def test_decreasing_times_and_unknown_keys_are_rejected(tmp_path):
    path = write(tmp_path, """scenario:
  ros__parameters:
    yaw_reference:
      times_s: [5.0, 1.0]
      values_deg: [1.0, 2.0]
""")
    with pytest.raises(ConfigError, match='non-decreasing'):
        load_scenario_parameters(path)
    path = write(tmp_path, 'scenario:\n  ros__parameters:\n    duraton_s: 3.0\n', 'b.yaml')
    with pytest.raises(ConfigError, match="did you mean 'duration_s'"):
        load_scenario_parameters(path)


def test_rates_must_divide_the_physics_rate():
    with pytest.raises(ConfigError, match='rates.imu_hz = 300 Hz must divide'):
        load_sim_parameters(None, {'rates.imu_hz': 300})
    with pytest.raises(ConfigError, match='not positive definite'):
        load_sim_parameters(None, {'vehicle.inertia_products_kg_m2': [2.0, 0.0, 0.0]})


def test_yaw_reference_blends_quintically():
    yaw = YawReference(0.0, [1.0, 3.0], [1.0, -1.0], transition_s=1.0)
    assert yaw(0.5) == 0.0
    assert yaw(1.5) == pytest.approx(0.5)       # the quintic's midpoint
    assert yaw(2.0) == pytest.approx(1.0)
    assert yaw(3.5) == pytest.approx(0.0)
    assert yaw(10.0) == pytest.approx(-1.0)
    assert YawReference(0.0, [1.0], [2.0], transition_s=0.0)(1.0) == 2.0
