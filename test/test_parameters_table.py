"""The README's parameter tables are the schemas': generated, so they cannot drift."""

from pathlib import Path

import pytest
from tethered_ukf.cli import main
from tethered_ukf.commands.parameters import markdown_table, replace_tables
from tethered_ukf.config import ESTIMATOR_PARAMS, ParamSpec

README = Path(__file__).resolve().parent.parent / 'README.md'


def test_readme_tables_equal_the_generated_ones():
    text = README.read_text(encoding='utf-8')
    assert replace_tables(text) == text, (
        'the README parameter tables are out of date: run '
        '`tethered-ukf parameters --update README.md`')
    # one row per parameter of each schema
    rows = [line for line in text.splitlines() if line.startswith('| `')]
    assert sum(line.startswith('| `mounting.imu_rpy_deg`') for line in rows) == 2
    assert sum(line.startswith('| `noise.gyro_rms_deg_s`') for line in rows) == 2


def test_table_rows_say_type_default_unit_range_and_run_time():
    table = markdown_table([
        ParamSpec('noise.x', 0.5, 'A noise | with a bar', 'deg', low=0.0, high=2.0),
        ParamSpec('mode', 'auto', 'Mode', choices=('auto', 'known'), read_only=True),
        ParamSpec('v', [1.0, 2.0, 3.0], 'Vector', 'm', length=3, read_only=True)])
    lines = table.splitlines()
    assert lines[2] == ('| `noise.x` | float | `0.5` | deg | [0, 2] | yes | '
                        'A noise \\| with a bar |')
    assert lines[3] == '| `mode` | str | `auto` |  | `auto`, `known` |  | Mode |'
    assert lines[4] == '| `v` | float[] | `[1, 2, 3]` | m | 3 elements |  | Vector |'


def test_update_rewrites_a_stale_file_and_refuses_one_without_markers(tmp_path, capsys):
    stale = tmp_path / 'doc.md'
    stale.write_text('x\n<!-- parameters:estimator_node -->\nSTALE ROW\n'
                     '<!-- /parameters:estimator_node -->\n<!-- parameters:sim_node -->\n'
                     '<!-- /parameters:sim_node -->\n<!-- parameters:controller_node -->\n'
                     '<!-- /parameters:controller_node -->\n')
    assert main(['parameters', '--update', str(stale)]) == 0
    text = stale.read_text()
    assert 'STALE ROW' not in text and text.count('| `') > len(ESTIMATOR_PARAMS)
    assert replace_tables(text) == text
    bare = tmp_path / 'bare.md'
    bare.write_text('no markers\n')
    assert main(['parameters', '--update', str(bare)]) == 2
    assert 'expected one "<!-- parameters:estimator_node -->"' in capsys.readouterr().err
    assert main(['parameters', '--node', 'sim_node']) == 0
    assert capsys.readouterr().out.count('\n') > 50


@pytest.mark.parametrize('node', ['estimator_node', 'sim_node'])
def test_json_lists_every_parameter(node, capsys):
    import json
    assert main(['parameters', '--node', node, '--json']) == 0
    listed = json.loads(capsys.readouterr().out)
    names = [p['name'] for p in listed]
    assert len(names) == len(set(names)) > 50
    assert ('mounting.imu_rpy_deg' in names) and ('geometry.imu_from_com_m' in names)
