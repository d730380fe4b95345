"""
The one feeding rule of the live node and the offline replay.

Samples go to the estimator in the order they arrive (the node's subscription callbacks,
the bag's log-time order), each at once; after every accepted IMU sample the estimator
ticks and, once initialised, returns the estimate stamped with that sample. Nothing
waits for other streams: the fusion horizon (:mod:`tethered_ukf.horizon`) puts samples
that arrive within its lag in stamp order, so the estimates depend on the stamps alone
and the node equals the replay of the same data.
"""

from __future__ import annotations

from .estimator import Estimate, Estimator
from .samples import Sample

__all__ = ['feed']


def feed(estimator: Estimator, sensor: str, sample: Sample) -> Estimate | None:
    """
    Give one arriving sample to the estimator; return the estimate it produced, if any.

    Parameters
    ----------
    estimator
        Receives ``sample`` with :meth:`~tethered_ukf.estimator.Estimator.add`.
    sensor
        The input the sample came from (``imu``, ``encoders``, ...).
    sample
        The converted sample.

    Returns
    -------
    Estimate or None
        The estimate at this IMU sample when ``sample`` was an accepted IMU sample and
        the filter runs; None otherwise.

    """
    if estimator.add(sample) and sensor == 'imu':
        return estimator.tick()
    return None
