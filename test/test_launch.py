"""
Launch files: structure, executables, installed files and parameters, without ``launch``.

The ``launch`` and ``launch_ros`` packages have no PyPI wheel, so these tests cannot run
``ros2 launch``; they check what it would rely on instead: every node's executable is one
that setup.py installs to ``lib/tethered_ukf``, every ``$(find-pkg-share tethered_ukf)``
file is installed by setup.py's data files, every ``$(var)`` names a declared argument,
and every parameter set on a node is in that node's schema with a valid value.
"""

from pathlib import Path
import re
import shlex
import xml.etree.ElementTree as ElementTree

import pytest
from tethered_ukf.config import (CONTROLLER_PARAMS, ESTIMATOR_PARAMS, load_parameters,
                                 validate_value)
from tethered_ukf.sim.parameters import SIM_PARAMS
import yaml

ROOT = Path(__file__).resolve().parent.parent
LAUNCH_FILES = sorted((ROOT / 'launch').glob('*.launch.xml'))
# The node's parameter schema, by executable (use_sim_time is rclpy's own).
SCHEMAS = {'estimator_node': ESTIMATOR_PARAMS, 'sim_node': SIM_PARAMS, 'recorder': (),
           'controller_node': CONTROLLER_PARAMS}
SUBSTITUTION = re.compile(r'\$\((\S+)(?: ([^)]*))?\)')


def installed_files(distribution):
    """Install path (relative to the prefix) -> source file, from setup.py's data files."""
    return {f'{folder}/{Path(source).name}': ROOT / source
            for folder, sources in distribution.data_files for source in sources}


def arguments(root):
    return {arg.get('name'): arg.get('default') for arg in root.iter('arg')}


def substitute(text, args):
    """Resolve $(var) with the arguments' defaults and $(find-pkg-share) to 'share/PKG'."""
    def one(match):
        kind, value = match.group(1), match.group(2)
        if kind == 'var':
            return args[value]
        if kind == 'find-pkg-share':
            return f'share/{value}'
        raise AssertionError(f'substitution $({kind}) is not resolved by this test')
    # An argument's default may itself hold a substitution, as launch allows.
    while SUBSTITUTION.search(text):
        text = SUBSTITUTION.sub(one, text)
    return text


def node_parameters(node, args):
    """Parameter name -> value (typed as launch_ros types a string) set on a <node>."""
    return {p.get('name'): yaml.safe_load(substitute(p.get('value'), args))
            for p in node.findall('param') if p.get('name') is not None}


def test_there_are_the_two_launch_files():
    assert [p.name for p in LAUNCH_FILES] == ['estimator.launch.xml', 'sim_pipeline.launch.xml']


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_nodes_name_executables_that_setup_py_installs(path, distribution):
    root = ElementTree.parse(path).getroot()
    assert root.tag == 'launch'
    scripts = {entry.split('=')[0].strip()
               for entry in distribution.entry_points['console_scripts']}
    # colcon's ament_python build installs console scripts where setup.cfg says; ros2 run
    # and launch look for them in lib/<package>.
    install = distribution.get_option_dict('install')
    assert install['install_scripts'][1] == '$base/lib/tethered_ukf'
    nodes = list(root.iter('node'))
    assert nodes
    for node in nodes:
        assert node.get('pkg') == 'tethered_ukf'
        assert node.get('exec') in scripts, node.get('exec')
        assert node.get('name') == node.get('exec')


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_package_files_are_installed_and_arguments_are_declared_and_used(path, distribution):
    text = path.read_text()
    root = ElementTree.fromstring(text)
    args = arguments(root)
    installed = installed_files(distribution)
    # The file itself is installed where $(find-pkg-share tethered_ukf)/launch finds it.
    assert installed[f'share/tethered_ukf/launch/{path.name}'] == path
    shared = re.findall(r'\$\(find-pkg-share tethered_ukf\)/([^"\s]+)', text)
    assert shared
    for relative in shared:
        source = installed.get(f'share/tethered_ukf/{relative}')
        assert source is not None and source.is_file(), relative
    used = set(re.findall(r'\$\(var (\w+)\)', text))
    assert used == set(args), 'every argument is used, every $(var) is declared'
    for arg in root.iter('arg'):
        assert arg.get('description'), arg.get('name')
    # Every attribute resolves with the defaults (no substitution this test cannot read).
    for element in root.iter():
        for value in element.attrib.values():
            substitute(value, args)


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_node_parameters_are_in_the_schema_and_valid(path):
    root = ElementTree.parse(path).getroot()
    args = arguments(root)
    for node in root.iter('node'):
        schema = {spec.name: spec for spec in SCHEMAS[node.get('exec')]}
        for name, value in node_parameters(node, args).items():
            if name == 'use_sim_time':
                assert isinstance(value, bool)
                continue
            assert name in schema, f'{node.get("exec")} has no parameter {name}'
            assert validate_value(schema[name], value, path.name) == value


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
@pytest.mark.parametrize('namespace', ['', 'uav1'])
def test_parameter_files_reach_the_node_under_a_namespace(path, namespace, distribution):
    root = ElementTree.parse(path).getroot()
    args = dict(arguments(root), namespace=namespace)
    installed = installed_files(distribution)
    for node in root.iter('node'):
        files = [substitute(p.get('from'), args) for p in node.findall('param')
                 if p.get('from') is not None]
        if node.get('exec') in ('recorder', 'controller_node'):    # no parameter file
            assert files == []
            continue
        assert len(files) == 1
        source = installed[files[0]]
        fqn = '/'.join(['', namespace, node.get('name')]).replace('//', '/')
        schema = SCHEMAS[node.get('exec')]
        # The values the node reads under its namespace are the file's full set.
        assert (load_parameters(schema, source, fqn)
                == load_parameters(schema, source, node.get('name')))


def test_estimator_launch_arguments():
    root = ElementTree.parse(ROOT / 'launch' / 'estimator.launch.xml').getroot()
    args = arguments(root)
    assert args == {'namespace': '',
                    'params_file': '$(find-pkg-share tethered_ukf)/config/estimator.yaml',
                    'use_sim_time': 'false'}
    (node,) = root.iter('node')
    assert node.get('namespace') == '$(var namespace)'
    assert node_parameters(node, dict(args, use_sim_time='true')) == {'use_sim_time': True}


def test_sim_pipeline_runs_the_estimator_on_sim_time_and_records_on_request():
    root = ElementTree.parse(ROOT / 'launch' / 'sim_pipeline.launch.xml').getroot()
    args = arguments(root)
    nodes = {node.get('exec'): node for node in root.iter('node')}
    assert set(nodes) == {'sim_node', 'estimator_node', 'recorder', 'controller_node'}
    assert node_parameters(nodes['estimator_node'], args) == {'use_sim_time': True}
    assert node_parameters(nodes['recorder'], args) == {'use_sim_time': True}
    # the closed loop of experiment 2 on request
    assert node_parameters(nodes['controller_node'], args) == {'use_sim_time': True}
    assert nodes['controller_node'].get('if') == '$(var closed_loop)'
    assert args['closed_loop'] == 'false'
    sim = node_parameters(nodes['sim_node'], args)
    assert sim == {'scenario': 'experiment1', 'seed': 1, 'real_time_factor': 1.0,
                   'wait_for_subscribers': 1}
    assert nodes['recorder'].get('if') == '$(var record)' and args['record'] == 'false'
    assert all(node.get('if') is None for name, node in nodes.items()
               if name not in ('recorder', 'controller_node'))


def test_recorder_arguments_parse_and_name_the_pipeline_topics():
    from tethered_ukf.nodes.recorder import build_parser
    root = ElementTree.parse(ROOT / 'launch' / 'sim_pipeline.launch.xml').getroot()
    args = arguments(root)
    (recorder,) = [n for n in root.iter('node') if n.get('exec') == 'recorder']
    cli = build_parser().parse_args(shlex.split(substitute(recorder.get('args'), args)))
    assert cli.out == 'tethered_ukf_sim_run' and cli.discovery_timeout == 30.0
    sim = {s.name: s.default for s in SIM_PARAMS}
    estimator = {s.name: s.default for s in ESTIMATOR_PARAMS}
    # Relative names, so that they follow the namespace like the nodes' own topics.
    expected = {sim['topics.truth_odom'], sim['topics.truth_tether'],
                sim['topics.truth_biases'], estimator['topics.odom'],
                estimator['topics.pose'], estimator['topics.tether']}
    assert set(cli.topics) == expected
    assert not any(topic.startswith('/') for topic in cli.topics)
