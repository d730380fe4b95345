"""Help, usage errors and a missing bag import no numerical library (they are instant)."""

import json
from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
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
    # bad values: refused before the libraries that would use them load
    (['replay', 'bags/experiment1_seed1', '--set', 'no.such=1'], 2),
    (['replay', 'bags/experiment1_seed1', '--set', 'noise.gyro_rms_deg_s=-1'], 2),
    (['replay', 'bags/experiment1_seed1', '--config', '/nonexistent.yaml'], 2),
    (['evaluate', '--seeds', '0'], 2),
    (['evaluate', '--jobs', '0'], 2),
    (['evaluate', '--tuning-costs'], 2),            # needs --bound
    (['evaluate', '--scenario', 'no_such_scenario'], 2),
    (['evaluate', '--set', 'no.such=1'], 2),
    (['evaluate', '--set', 'wmm.decimal_year=2030'], 2),   # outside WMM2010's lifespan
    (['evaluate', '--faults', '--fault', 'no_such_fault'], 2),
    (['simulate', '--duration', '-1'], 2),
    (['simulate', '--scenario', 'no_such_scenario'], 2),
    (['scenarios', '--seeds', '0'], 2),
    (['demo', '--rate', '0'], 2),
    (['latency', '--duration', '0'], 2),
])
def test_startup_paths_import_no_numerical_library(words, status):
    done = subprocess.run([sys.executable, '-c', PROBE, *words], capture_output=True,
                          text=True, timeout=120, cwd=ROOT)
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report['status'] == status, done.stderr
    # numpy (0.1 s) is imported by a few command modules themselves; nothing heavier
    allowed = [['numpy']] if words[0] in ('evaluate', 'demo', 'latency') else []
    assert report['loaded'] in [[]] + allowed, (report, done.stderr)
    if status == 2:
        assert 'error:' in done.stderr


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
