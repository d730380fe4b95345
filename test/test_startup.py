"""Help, usage errors and a missing bag import no numerical library (they are instant)."""

import json
import subprocess
import sys

import pytest

HEAVY = ('numpy', 'scipy', 'rosbags', 'matplotlib')
PROBE = """
import json, sys
from tethered_ukf.cli import main
try:
    status = main(sys.argv[1:])
except SystemExit as exc:
    status = exc.code
print(json.dumps({'status': status, 'loaded': [m for m in %r if m in sys.modules]}))
""" % (HEAVY,)


@pytest.mark.parametrize('words, status', [
    (['--help'], 0),
    (['nonsense'], 2),
    (['replay'], 2),                      # the bag argument is missing
    (['replay', '--help'], 0),
    (['replay', '/nonexistent/bag'], 2),
    (['bench', '--help'], 0),
    (['bench', '--repeats', 'x'], 2),
    (['evaluate', '--help'], 0),
])
def test_startup_paths_import_no_numerical_library(words, status):
    done = subprocess.run([sys.executable, '-c', PROBE, *words], capture_output=True,
                          text=True, timeout=120)
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report['status'] == status, done.stderr
    assert report['loaded'] == [] or words[0] == 'evaluate' and report['loaded'] == ['numpy']


def test_a_missing_bag_is_one_clear_line():
    done = subprocess.run([sys.executable, '-m', 'tethered_ukf', 'replay', '/nonexistent/bag'],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr == 'tethered-ukf replay: error: no bag at /nonexistent/bag\n'


def test_every_command_is_listed_by_help_and_builds_its_options():
    done = subprocess.run([sys.executable, '-m', 'tethered_ukf', '--help'],
                          capture_output=True, text=True, timeout=120)
    from tethered_ukf.cli import build_parser, COMMANDS
    for name in COMMANDS:
        # argparse puts a long name's help on the next line
        assert f'    {name} ' in done.stdout or f'    {name}\n' in done.stdout
    # with every module loaded, each command parses its own options
    parser = build_parser(every_command=True)
    assert parser.parse_args(['bench', '--repeats', '5']).repeats == 5
    assert str(parser.parse_args(['replay', 'x', '--no-out']).bag) == 'x'


def test_the_live_node_imports_neither_bag_files_nor_every_message_definition():
    # What a node's start does without (0.4 s of its 2 s to a first estimate here): rosbags'
    # bag classes and the MCAP library (the node reads no file), the type store's every
    # distribution (its messages decode through tethered_ukf.bag.cdr), scipy's rotations.
    absent = ('rosbags.highlevel', 'rosbags.rosbag2', 'rosbags.typesys.stores.ros2_jazzy',
              'mcap', 'scipy.spatial', 'tethered_ukf.bag.reader', 'tethered_ukf.bag.writer')
    probe = ('import json, sys\n'
             'import tethered_ukf.nodes.estimator_node\n'
             'from tethered_ukf import bag\n'
             f'loaded = [m for m in {absent!r} if m in sys.modules]\n'
             'store = bag.TYPESTORE\n'
             "print(json.dumps({'loaded': loaded, 'reader': bag.BagReader.__module__,\n"
             "                  'header': 'std_msgs/msg/Header' in store.types}))\n")
    done = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report == {'loaded': [], 'reader': 'tethered_ukf.bag.reader', 'header': True}
