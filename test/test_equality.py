"""
The optimised filter gives the same estimates as the code before the optimisation.

``test/data/reference_estimates_seed1.npz`` holds the estimates of the first 15 s of
``bags/experiment1_seed1`` (encoders at 100 Hz, magnetometer and altimeter at 10 Hz, the
start of experiment 1's moves) as the estimator computed them before its numpy path was
rewritten (commit 5999688: Cholesky downdate by Python hyperbolic rotations, ``scipy.linalg``
QR and solves, the output transform unchanged). Regenerate it only for a deliberate change
of the estimates: ``python test/test_equality.py --write`` (the file here was written so
by the code of commit 5999688, from ``git archive 5999688``; rewritten with ``--write``
when the initial covariance became that of the initialisation map, branch ``init``, whose
estimates move by a deliberate change of the start, not of the numerics; and again, on
the numpy path, when a start whose IMU reads only its noise became a start at rest,
README "The start"; and when the start ran through its window, tethered_ukf/start_window.py).
"""

from pathlib import Path
import sys

import numpy as np
from tethered_ukf import bag
from tethered_ukf.conversions import sample_from_record
from tethered_ukf.estimator import Estimator, EstimatorSettings
from tethered_ukf.replay import input_topics
from tethered_ukf.scheduling import feed

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / 'bags' / 'experiment1_seed1'
REFERENCE = Path(__file__).with_name('data') / 'reference_estimates_seed1.npz'
DURATION_S = 15.0
#: The state of every 5th estimate is kept, the covariances of every 50th (a small file).
STATE_EVERY = 5
COVARIANCE_EVERY = 50
#: The published quantities derived from the state, kept with it.
PUBLISHED = ('position_enu_m', 'quaternion', 'euler_rad', 'velocity_body_m_s',
             'angular_rate_body_rad_s')


def bag_estimates(settings: EstimatorSettings, duration_s: float = DURATION_S
                  ) -> tuple[Estimator, list]:
    """Feed the first ``duration_s`` of the shipped bag; return the estimator and estimates."""
    by_topic = {t: s for s, t in input_topics(settings).items()}
    joint_names = settings.parameters['encoder_joint_names']
    est = Estimator(settings)
    estimates = []
    with bag.BagReader(BAG) as reader:
        # the replay's choice of inputs (tethered_ukf/replay.py)
        wanted = {t: m for t, m in reader.topics.items() if t in by_topic
                  and (by_topic[t] != 'platform' or settings.platform_motion != 'unknown')}
        end_ns = reader.start_ns + int(duration_s * 1e9)
        for topic, log_ns, record in reader.records(wanted):
            if log_ns > end_ns:
                break
            sensor = by_topic[topic]
            e = feed(est, sensor, sample_from_record(sensor, record, joint_names))
            if e is not None:
                estimates.append(e)
    return est, estimates


def run_estimator(duration_s: float = DURATION_S) -> dict[str, np.ndarray]:
    """Return the estimates of :func:`bag_estimates` (default settings) as arrays."""
    _, estimates = bag_estimates(EstimatorSettings.load(), duration_s)
    stamps, states, covariances, pose, twist = [], [], [], [], []
    published = {k: [] for k in PUBLISHED}
    for count, e in enumerate(estimates):
        if count % COVARIANCE_EVERY == 0:
            covariances.append(e.covariance)
            pose.append(e.pose_covariance)
            twist.append(e.twist_covariance)
        if count % STATE_EVERY == 0:
            stamps.append(e.stamp_s)
            states.append(e.state)
            for k in PUBLISHED:
                published[k].append(getattr(e, k))
    return {'stamp_s': np.array(stamps), 'state': np.array(states),
            'covariance': np.array(covariances), 'pose_covariance': np.array(pose),
            'twist_covariance': np.array(twist), **{k: np.array(v) for k, v in published.items()}}


def test_estimates_equal_the_reference_to_1e_10():
    ref = np.load(REFERENCE)
    new = run_estimator()
    np.testing.assert_array_equal(new['stamp_s'], ref['stamp_s'])
    assert len(ref['stamp_s']) * STATE_EVERY > 1400
    for key in ('state', 'covariance', 'pose_covariance', 'twist_covariance') + PUBLISHED:
        # relative to each quantity's scale: the magnetometer bias is ~1e-6 T, q3 ~10 m
        scale = np.maximum(np.abs(ref[key]).max(axis=0), 1e-300)
        err = np.abs(new[key] - ref[key]) / scale
        assert err.max() <= 1e-10, (key, float(err.max()))


if __name__ == '__main__' and sys.argv[1:] == ['--write']:
    np.savez_compressed(REFERENCE, **run_estimator())
    print(f'wrote {REFERENCE}')
