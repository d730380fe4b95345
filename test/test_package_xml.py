"""package.xml: a well-formed format-3 manifest that declares every import of the package."""

import ast
import hashlib
from pathlib import Path
import re
import sys
import xml.etree.ElementTree as ElementTree

from catkin_pkg.package import parse_package_string
import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
MANIFEST = ROOT / 'package.xml'

# Import name -> rosdep key, for every third-party module that tethered_ukf/ imports,
# at the top of a module or lazily inside a function, and every ROS package whose
# messages it names as 'package/msg/Type' (the nodes import those classes by name).
RUNTIME_KEYS = {
    'mcap': 'python3-mcap-pip',
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib',
    'tqdm': 'python3-tqdm',
    'rosbags': 'python3-rosbags-pip',
    'pygeomag': 'python3-pygeomag-pip',
    'threadpoolctl': 'python3-threadpoolctl-pip',
    'rclpy': 'rclpy',
    'rcl_interfaces': 'rcl_interfaces',
    'ament_index_python': 'ament_index_python',
    'builtin_interfaces': 'builtin_interfaces',
    'std_msgs': 'std_msgs',
    'sensor_msgs': 'sensor_msgs',
    'nav_msgs': 'nav_msgs',
    'geometry_msgs': 'geometry_msgs',
    'diagnostic_msgs': 'diagnostic_msgs',
    'std_srvs': 'std_srvs',
    'rosgraph_msgs': 'rosgraph_msgs',
    'tf2_msgs': 'tf2_msgs',
    # estimator_node's TF broadcaster (imported lazily: not on PyPI); the Python tf2_ros
    # module is the tf2_ros_py package
    'tf2_ros': 'tf2_ros_py',
}
# The same for test/ (beyond the runtime ones): test_depend keys.
TEST_KEYS = {
    'pytest': 'python3-pytest',
    'hypothesis': 'python3-hypothesis',
    'mcap_ros2': 'mcap-ros2-support',
    'catkin_pkg': 'python3-catkin-pkg',
    'ament_flake8': 'ament_flake8',
    'ament_pep257': 'ament_pep257',
    'setuptools': 'python3-setuptools',
    # the lifecycle services' types (rclpy.lifecycle uses them at run time too)
    'lifecycle_msgs': 'lifecycle_msgs',
}
# Imported by tethered_ukf/ only where it is optional and says so when missing (the
# benchmark's comparison with filterpy, the compiled SR-UKF step): test_depend keys, in
# setup.py's test extra.
OPTIONAL_KEYS = {'filterpy': 'python3-filterpy-pip', 'numba': 'python3-numba-pip'}
# Keys that ros/rosdistro's rosdep/python.yaml does not define (checked by hand): the
# package defines them in rosdep/tethered_ukf.yaml, with the pip package they install.
LOCAL_KEYS = {'python3-pygeomag-pip': 'pygeomag', 'python3-threadpoolctl-pip': 'threadpoolctl',
              'python3-mcap-pip': 'mcap'}
LOCAL_TEST_KEYS = {'python3-filterpy-pip': 'filterpy', 'python3-numba-pip': 'numba'}
# pip distribution name -> import name, where they differ.
DISTRIBUTION_IMPORTS = {'pyyaml': 'yaml'}

# The format-3 schema (package_format3.xsd) as an ordered content model: name, version,
# description, then people/licences/urls in any order, then dependencies, then export.
HEAD = ('name', 'version', 'description')
PEOPLE = {'maintainer', 'license', 'url', 'author'}
DEPENDENCIES = {'build_depend', 'build_export_depend', 'buildtool_depend',
                'buildtool_export_depend', 'exec_depend', 'depend', 'doc_depend',
                'test_depend', 'conflict', 'replace', 'group_depend', 'member_of_group'}
VERSION_ATTRIBUTES = {'version_lt', 'version_lte', 'version_eq', 'version_gte', 'version_gt',
                      'condition'}
ATTRIBUTES = {'maintainer': {'email'}, 'author': {'email'}, 'license': {'file'},
              'url': {'type'}, 'name': set(), 'version': {'compatibility'},
              'description': set(), 'export': set(),
              **{tag: VERSION_ATTRIBUTES for tag in DEPENDENCIES}}
EMAIL = re.compile(r'^[-a-zA-Z0-9_%+]+(\.[-a-zA-Z0-9_%+]+)*@[-a-zA-Z0-9%]+'
                   r'(\.[-a-zA-Z0-9%]+)*\.[a-zA-Z]{2,}$')


def check_manifest(text):
    """
    Check a package.xml against the format-3 essentials, the way xmllint would.

    Returns
    -------
    list of str
        One line per problem; empty when the manifest is valid.

    """
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError as exc:
        return [f'not well-formed XML: {exc}']
    problems = []
    if not re.search(r'<\?xml-model href="http://download\.ros\.org/schema/'
                     r'package_format3\.xsd"', text):
        problems.append('no <?xml-model?> pointing at package_format3.xsd')
    if root.tag != 'package' or root.get('format') != '3':
        problems.append(f'root is <{root.tag} format={root.get("format")!r}>, '
                        'not <package format="3">')
    tags = [child.tag for child in root]
    # Walk the content model: HEAD in order, then PEOPLE*, DEPENDENCIES*, export?.
    stage = 0
    for position, tag in enumerate(tags):
        if position < len(HEAD):
            if tag != HEAD[position]:
                problems.append(f'element {position + 1} is <{tag}>, expected <{HEAD[position]}>')
            continue
        wanted = [PEOPLE, DEPENDENCIES, {'export'}]
        new_stage = next((i for i in range(stage, 3) if tag in wanted[i]), None)
        if new_stage is None:
            where = 'unknown element' if tag not in set().union(*wanted) else 'out of order'
            problems.append(f'<{tag}>: {where}')
        else:
            stage = new_stage
    if tags.count('export') > 1:
        problems.append('more than one <export>')
    for child in root:
        extra = set(child.attrib) - ATTRIBUTES.get(child.tag, set())
        if extra:
            problems.append(f'<{child.tag}> has unknown attributes {sorted(extra)}')
        if child.tag != 'export' and not (child.text or '').strip():
            problems.append(f'<{child.tag}> is empty')
    texts = {tag: [(c.text or '').strip() for c in root.findall(tag)]
             for tag in ('name', 'version', 'description', 'maintainer', 'license')}
    for tag, values in texts.items():
        if not values:
            problems.append(f'no <{tag}>')
        elif tag in HEAD and len(values) > 1:
            problems.append(f'more than one <{tag}>')
    if texts['name'] and not re.fullmatch(r'[a-z][a-z0-9_]*', texts['name'][0]):
        problems.append(f'package name {texts["name"][0]!r} is not lower case [a-z0-9_]')
    if texts['version'] and not re.fullmatch(r'\d+\.\d+\.\d+', texts['version'][0]):
        problems.append(f'version {texts["version"][0]!r} is not MAJOR.MINOR.PATCH')
    for maintainer in root.findall('maintainer'):
        if not EMAIL.match(maintainer.get('email', '')):
            problems.append(f'maintainer e-mail {maintainer.get("email")!r} is not valid')
    for url in root.findall('url'):
        if url.get('type', 'website') not in ('website', 'bugtracker', 'repository'):
            problems.append(f'<url type={url.get("type")!r}> is not a known type')
    for tag in DEPENDENCIES:
        names = [(c.text or '').strip() for c in root.findall(tag)]
        duplicated = sorted({n for n in names if names.count(n) > 1})
        if duplicated:
            problems.append(f'<{tag}> repeats {duplicated}')
    build_types = [(b.text or '').strip() for b in root.findall('export/build_type')]
    if build_types != ['ament_python']:
        problems.append(f'export build_type is {build_types}, expected ament_python')
    return problems


def third_party_imports(folder):
    """Top-level module names imported anywhere in the .py files under a folder."""
    found = {}
    for path in sorted(folder.rglob('*.py')):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split('.')[0]
                # the package, and the folder's own modules (test/node_processes.py)
                local = (top in ('tethered_ukf', '__future__')
                         or (folder / f'{top}.py').is_file())
                if top not in sys.stdlib_module_names and not local:
                    found.setdefault(top, path.relative_to(ROOT))
    return found


def named_ros_packages(folder):
    """ROS packages whose interfaces the code names as 'package/msg/Type' strings."""
    pattern = re.compile(r'([a-z][a-z0-9_]*)/(msg|srv)/[A-Z][A-Za-z0-9]*')
    found = {}
    for path in sorted(folder.rglob('*.py')):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                match = pattern.fullmatch(node.value)
                if match:
                    found.setdefault(match.group(1), path.relative_to(ROOT))
    return found


@pytest.fixture(scope='module')
def manifest():
    return ElementTree.parse(MANIFEST).getroot()


def declared(manifest, *tags):
    return {(e.text or '').strip() for tag in tags for e in manifest.findall(tag)}


def test_manifest_is_well_formed_format_3():
    assert check_manifest(MANIFEST.read_text()) == []


def test_catkin_pkg_parses_it_without_warnings():
    warnings = []
    package = parse_package_string(MANIFEST.read_text(), str(MANIFEST), warnings=warnings)
    assert warnings == []
    assert package.name == 'tethered_ukf' and package.package_format == 3
    assert package.get_build_type() == 'ament_python'


@pytest.mark.parametrize('old, new, problem', [
    ('</package>', '', 'not well-formed XML'),
    ('<package format="3">', '<package format="2">', 'not <package format="3">'),
    ('<version>0.1.0</version>', '<version>0.1</version>', 'is not MAJOR.MINOR.PATCH'),
    ('<version>0.1.0</version>', '', 'element 2 is <description>, expected <version>'),
    ('  <license>Apache-2.0</license>\n', '', 'no <license>'),
    ('@tethered-ukf.org', '@localhost', 'is not valid'),
    ('<url type="repository">', '<url type="source">', 'is not a known type'),
    ('<build_type>ament_python</build_type>', '<build_type>ament_cmake</build_type>',
     'export build_type is'),
    ('<exec_depend>rclpy</exec_depend>', '<exec_depend>rclpy</exec_depend>'
     '<license>MIT</license>', '<license>: out of order'),
    ('<exec_depend>rclpy</exec_depend>', '<exec_depend>rclpy</exec_depend>'
     '<exec_depend>rclpy</exec_depend>', "<exec_depend> repeats ['rclpy']"),
    ('<exec_depend>rclpy</exec_depend>', '<run_depend>rclpy</run_depend>',
     '<run_depend>: unknown element'),
])
def test_the_check_refuses_a_broken_manifest(old, new, problem):
    text = MANIFEST.read_text()
    assert old in text
    problems = check_manifest(text.replace(old, new, 1))
    assert any(problem in p for p in problems), problems


def test_every_runtime_import_is_an_exec_depend(manifest):
    imports = third_party_imports(ROOT / 'tethered_ukf')
    imports.update(named_ros_packages(ROOT / 'tethered_ukf'))
    optional = {name: imports.pop(name) for name in OPTIONAL_KEYS if name in imports}
    assert set(optional) == set(OPTIONAL_KEYS)
    assert set(OPTIONAL_KEYS.values()) <= declared(manifest, 'test_depend')
    unmapped = {name: str(path) for name, path in imports.items() if name not in RUNTIME_KEYS}
    assert unmapped == {}, 'add these imports to RUNTIME_KEYS and package.xml'
    exec_keys = declared(manifest, 'exec_depend', 'depend')
    missing = {RUNTIME_KEYS[name] for name in imports} - exec_keys
    assert missing == set()
    # The mapping holds nothing that the code has stopped importing.
    assert set(RUNTIME_KEYS) == set(imports)
    # The imports this walk must see, lazy ones included (rclpy only inside functions in
    # commands/latency.py, pygeomag and matplotlib in their own modules).
    assert {'rclpy', 'pygeomag', 'matplotlib', 'threadpoolctl', 'sensor_msgs'} <= set(imports)


def test_every_test_import_is_declared(manifest):
    imports = third_party_imports(ROOT / 'test')
    keys = {**RUNTIME_KEYS, **TEST_KEYS, **OPTIONAL_KEYS}
    unmapped = sorted(set(imports) - set(keys))
    assert unmapped == [], 'add these imports to TEST_KEYS and package.xml'
    missing = {keys[name] for name in imports} - declared(manifest, 'exec_depend', 'depend',
                                                          'test_depend', 'buildtool_depend')
    assert missing == set()


def test_manifest_and_setup_py_agree(manifest, distribution):
    dist = distribution
    meta = dist.metadata
    assert manifest.findtext('name') == meta.name
    assert manifest.findtext('version') == meta.version
    assert manifest.findtext('license') == meta.license
    maintainer = manifest.find('maintainer')
    assert (maintainer.text, maintainer.get('email')) == (meta.maintainer, meta.maintainer_email)
    repository = manifest.find("url[@type='repository']")
    assert repository is not None and repository.text == meta.url
    assert meta.url.startswith('https://')
    # Each runtime pip requirement is a module the package imports, declared above.
    imports = third_party_imports(ROOT / 'tethered_ukf')
    for name in OPTIONAL_KEYS:
        assert name not in {re.match(r'[A-Za-z0-9_.-]+', r).group().lower()
                            for r in dist.install_requires}
        assert any(r.lower().startswith(name) for r in dist.extras_require['test'])
    for requirement in dist.install_requires:
        dist_name = re.match(r'[A-Za-z0-9_.-]+', requirement).group().lower()
        assert DISTRIBUTION_IMPORTS.get(dist_name, dist_name) in imports, requirement


def test_keys_missing_from_rosdistro_are_defined_in_the_shipped_rosdep_file(
        manifest, distribution):
    sources = yaml.safe_load((ROOT / 'rosdep' / 'tethered_ukf.yaml').read_text())
    assert set(sources) == set(LOCAL_KEYS) | set(LOCAL_TEST_KEYS)
    assert set(LOCAL_KEYS) <= declared(manifest, 'exec_depend')
    assert set(LOCAL_TEST_KEYS) <= declared(manifest, 'test_depend')
    for key, pip_name in LOCAL_TEST_KEYS.items():
        for platform in ('ubuntu', 'debian'):
            assert sources[key][platform] == {'pip': {'packages': [pip_name]}}, (key, platform)
    requirements = {re.match(r'[A-Za-z0-9_.-]+', r).group().lower()
                    for r in distribution.install_requires}
    for key, pip_name in LOCAL_KEYS.items():
        assert pip_name in requirements, key
        for platform in ('ubuntu', 'debian'):
            assert sources[key][platform] == {'pip': {'packages': [pip_name]}}, (key, platform)


def test_ament_xmllint_accepts_the_manifest():
    main = pytest.importorskip('ament_xmllint.main', reason='ament_xmllint is not installed '
                               '(apt: ros-jazzy-ament-xmllint; no PyPI wheel)').main
    assert main(argv=[str(MANIFEST)] + [str(p) for p in sorted(ROOT.glob('launch/*.xml'))]) == 0


# catkin_pkg's changelog parser still calls docutils' deprecated Node.traverse().
@pytest.mark.filterwarnings('ignore:nodes.Node.traverse:DeprecationWarning')
def test_changelog_is_catkin_style_with_this_version_and_a_forthcoming_section(manifest):
    from catkin_pkg.changelog import get_changelog_from_path
    path = ROOT / 'CHANGELOG.rst'
    changelog = get_changelog_from_path(str(path), 'tethered_ukf')
    versions = [version for version, _, _ in changelog.foreach_version()]
    assert versions[0] == manifest.findtext('version')
    headings = re.findall(r'^(.+)\n-+$', path.read_text(), re.MULTILINE)
    assert headings[0] == 'Forthcoming'
    assert headings[1] == f'{versions[0]} ({changelog.get_date_of_version(versions[0]):%Y-%m-%d})'


def test_license_is_the_apache_2_text():
    data = (ROOT / 'LICENSE').read_bytes()
    # Byte for byte Debian's /usr/share/common-licenses/Apache-2.0, the text of
    # apache.org/licenses/LICENSE-2.0.txt that pip packages ship too.
    assert hashlib.md5(data).hexdigest() == '3b83ef96387f14655fc854ddc3c6bd57'
    assert data.split()[:4] == [b'Apache', b'License', b'Version', b'2.0,']
