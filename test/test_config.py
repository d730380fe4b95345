"""The parameter schema and loader: shipped files, defaults and clear refusals."""

import pytest
from tethered_ukf.config import (ConfigError, default_config_path, ESTIMATOR_PARAMS,
                                 flatten, load_parameters, node_section_applies)
import yaml


def write(tmp_path, text):
    path = tmp_path / 'params.yaml'
    path.write_text(text)
    return path


def test_shipped_estimator_yaml_is_complete_and_equals_the_built_in_defaults():
    path = default_config_path('estimator.yaml')
    document = yaml.safe_load(path.read_text())
    # The wildcard key, so that a namespaced or renamed node still reads the file.
    assert list(document) == ['/**']
    in_file = flatten(document['/**']['ros__parameters'])
    names = {s.name for s in ESTIMATOR_PARAMS}
    assert set(in_file) == names, 'estimator.yaml must list every parameter'
    assert load_parameters(ESTIMATOR_PARAMS, path) == load_parameters(ESTIMATOR_PARAMS)


def test_paper_table_1_and_seville_defaults():
    values = load_parameters(ESTIMATOR_PARAMS)
    assert values['noise.accel_density_ug_rthz'] == 400.0
    assert values['noise.gyro_rms_deg_s'] == 0.05
    assert values['noise.encoder_rms_deg'] == 0.5
    assert values['noise.altimeter_rms_m'] == 0.1
    assert values['noise.magnetometer_rms_ut'] == 0.4
    assert values['wmm.model'] == 'WMM2010'
    assert (values['wmm.latitude_deg'], values['wmm.longitude_deg']) == (37.41, -5.99)


def test_file_values_override_defaults_and_ints_become_floats(tmp_path):
    path = write(tmp_path, 'estimator_node:\n  ros__parameters:\n    ukf:\n      alpha: 1\n'
                           '    noise: {gyro_rms_deg_s: 0.1}\n    use_sim_time: true\n')
    values = load_parameters(ESTIMATOR_PARAMS, path)
    assert values['ukf.alpha'] == 1.0 and isinstance(values['ukf.alpha'], float)
    assert values['noise.gyro_rms_deg_s'] == 0.1
    assert values['noise.encoder_rms_deg'] == 0.5


@pytest.mark.parametrize('key', ['/**', 'estimator_node', '/estimator_node',
                                 '/uav/estimator_node', '/fleet/uav1/estimator_node',
                                 '/**/estimator_node', '/*/estimator_node', '/uav/*'])
def test_every_key_ros_would_apply_to_the_node_is_read(tmp_path, key):
    path = write(tmp_path, f'{key}:\n  ros__parameters:\n    platform_motion: known\n'
                           '    ukf: {alpha: 0.5}\n')
    values = load_parameters(ESTIMATOR_PARAMS, path)
    assert values['platform_motion'] == 'known'
    assert values['ukf.alpha'] == 0.5


@pytest.mark.parametrize('key, node, applies', [
    # The fully qualified rows agree with what rclpy (Jazzy) reads through --params-file;
    # a bare name (offline tools, namespace unknown) takes every key that could apply.
    ('/**', '/estimator_node', True), ('/**', '/uav/estimator_node', True),
    ('estimator_node', '/estimator_node', True), ('estimator_node', '/uav/estimator_node', False),
    ('/uav/estimator_node', '/estimator_node', False),
    ('/uav/estimator_node', '/uav/estimator_node', True),
    ('/**/estimator_node', '/estimator_node', True),
    ('/**/estimator_node', '/a/b/estimator_node', True),
    ('/uav/*', '/estimator_node', False), ('/uav/*', '/uav/estimator_node', True),
    ('/*', '/uav/estimator_node', False), ('/**/other_node', '/uav/estimator_node', False),
    ('sim_node', 'estimator_node', False), ('/uav/*', 'estimator_node', True),
    ('/uav/estimator_node', 'estimator_node', True), ('/uav/sim_node', 'estimator_node', False),
])
def test_section_keys_match_as_in_ros(key, node, applies):
    assert node_section_applies(key, node) is applies


def test_sections_merge_in_file_order_later_wins(tmp_path):
    path = write(tmp_path, '/**:\n  ros__parameters:\n    ukf: {alpha: 0.5, beta: 3.0}\n'
                           'estimator_node:\n  ros__parameters:\n    ukf: {alpha: 0.25}\n'
                           'sim_node:\n  ros__parameters:\n    seed: 4\n')
    values = load_parameters(ESTIMATOR_PARAMS, path)
    assert (values['ukf.alpha'], values['ukf.beta']) == (0.25, 3.0)
    # A fully qualified name in another namespace skips the relative key, as ROS does.
    values = load_parameters(ESTIMATOR_PARAMS, path, '/uav/estimator_node')
    assert (values['ukf.alpha'], values['ukf.beta']) == (0.5, 3.0)
    message = (r"no section for node '/uav/sim_node': expected "
               r'"/\*\*:" or "/uav/sim_node:" \(found: estimator_node\)')
    with pytest.raises(ConfigError, match=message):
        load_parameters(ESTIMATOR_PARAMS, write(tmp_path, 'estimator_node: {}\n'),
                        '/uav/sim_node')


def test_two_literal_namespaces_are_refused_when_the_namespace_is_unknown(tmp_path):
    text = ('/a/estimator_node:\n  ros__parameters:\n    ukf: {alpha: 0.5}\n'
            '/b/estimator_node:\n  ros__parameters:\n    ukf: {alpha: 0.25}\n')
    path = write(tmp_path, text)
    with pytest.raises(ConfigError, match=r'several namespaces \(/a, /b\); keep one'):
        load_parameters(ESTIMATOR_PARAMS, path)
    assert load_parameters(ESTIMATOR_PARAMS, path, '/b/estimator_node')['ukf.alpha'] == 0.25


@pytest.mark.parametrize('body, message', [
    ('noise: {gyro_rms_deg_s: -1.0}',
     r"'noise.gyro_rms_deg_s' = -1.0 is out of range; allowed: float in \[1e-06, 100\] deg/s"),
    ('platform_motion: sometimes',
     r"'platform_motion' = 'sometimes' is not allowed; allowed: str one of 'known'"),
    ('geometry: {imu_from_com_m: [0.1, 0.2]}',
     r"'geometry.imu_from_com_m' = \[0.1, 0.2\] has 2 elements; allowed: float\[\] 3 elements"),
    ('ukf: {alpha: fast}', r"'ukf.alpha' = 'fast' is not a number"),
    ('ukf: {alpha: .nan}', r"'ukf.alpha' = nan is not finite"),
    ('noise: {gyro_rms: 0.1}', r"unknown parameter 'noise.gyro_rms' \(did you mean "
                               r"'noise.gyro_rms_deg_s'\?\)"),
    ('rate_hz: true', r"'rate_hz' = True is not a number"),
])
def test_bad_values_are_refused_naming_the_parameter_and_the_range(tmp_path, body, message):
    path = write(tmp_path, 'estimator_node:\n  ros__parameters:\n    ' + body + '\n')
    with pytest.raises(ConfigError, match=message) as info:
        load_parameters(ESTIMATOR_PARAMS, path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize('text, message', [
    ('other_node:\n  ros__parameters: {}\n', "no section for node 'estimator_node'"),
    ('estimator_node:\n  alpha: 1\n', 'must hold "ros__parameters:"'),
    ('estimator_node: [1, 2\n', 'not valid YAML'),
    ('- 1\n- 2\n', 'expected a mapping'),
])
def test_malformed_files_are_refused(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        load_parameters(ESTIMATOR_PARAMS, write(tmp_path, text))


def test_missing_file_and_overrides(tmp_path):
    with pytest.raises(ConfigError, match='cannot read parameter file'):
        load_parameters(ESTIMATOR_PARAMS, tmp_path / 'absent.yaml')
    values = load_parameters(ESTIMATOR_PARAMS, overrides={'platform_motion': 'unknown'})
    assert values['platform_motion'] == 'unknown'
    with pytest.raises(ConfigError, match="unknown parameter 'nope'"):
        load_parameters(ESTIMATOR_PARAMS, overrides={'nope': 1})


def test_every_spec_has_a_description_and_a_valid_default():
    for spec in ESTIMATOR_PARAMS:
        assert spec.description, spec.name
        if spec.kind in ('float', 'int'):
            assert spec.low is not None and spec.high is not None, spec.name


def test_the_fast_discovery_profile_is_a_default_fast_dds_profile():
    # Fast DDS reads it only when well formed and in its namespace; a typo makes it silently
    # fall back to the 3 s announcements (README "Speed": first estimate 1.4-4.6 s).
    from xml.etree import ElementTree

    root = ElementTree.parse(default_config_path('fastdds_discovery.xml')).getroot()
    ns = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    assert root.tag == '{%s}profiles' % ns['f']
    participant = root.find('f:participant', ns)
    assert participant.get('is_default_profile') == 'true'
    discovery = participant.find('f:rtps/f:builtin/f:discovery_config', ns)
    assert int(discovery.find('f:initialAnnouncements/f:count', ns).text) == 10
    period_ns = int(discovery.find('f:initialAnnouncements/f:period/f:nanosec', ns).text)
    assert period_ns == 50_000_000
    assert int(discovery.find('f:leaseAnnouncement/f:sec', ns).text) == 1
