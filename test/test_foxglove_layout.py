"""The shipped Foxglove layout: valid JSON whose panels name topics and frames we write."""

import json
import re

from tethered_ukf.config import default_config_path
from tethered_ukf.estimator import EstimatorSettings
from tethered_ukf.replay import output_topics, TRUTH_TOPICS

LAYOUT = default_config_path('foxglove_layout.json')


def panel_ids(node):
    """Return the panel ids of a mosaic layout tree."""
    if isinstance(node, str):
        return [node]
    return panel_ids(node['first']) + panel_ids(node['second'])


def test_layout_panels_show_the_topics_a_replay_writes():
    layout = json.loads(LAYOUT.read_text())
    ids = panel_ids(layout['layout'])
    assert sorted(ids) == sorted(layout['configById'])
    assert {i.split('!')[0] for i in ids} >= {'3D', 'Plot', 'DiagnosticSummary'}
    written = set(output_topics(EstimatorSettings.load()).values())
    known = written | set(TRUTH_TOPICS.values()) | {'/diagnostics'}
    paths = [p['value'] for i in ids if i.startswith('Plot!')
             for p in layout['configById'][i]['paths']]
    assert len(paths) >= 10
    topics = {re.match(r'(/[^.]+)\.', p).group(1) for p in paths}
    assert topics <= known, topics - known
    # the tether angles, their sigmas and the attitude: the estimates themselves
    assert {'/tethered_ukf/tether', '/tethered_ukf/tether_std', '/tethered_ukf/odom'} <= topics
    scene = layout['configById']['3D!scene']
    assert scene['followTf'] == 'tether_anchor'
    assert set(scene['topics']) <= known | {'/altimeter'}


def test_layout_is_installed(distribution):
    shares = dict(distribution.data_files)
    assert 'config/foxglove_layout.json' in shares['share/tethered_ukf/config']
