"""
The simulator's topics: which messages a batch of simulated ticks becomes.

One place decides every topic, type, frame and QoS, for the bag writer
(``tethered-ukf simulate``) and the live ``sim_node`` alike, so a bag and a live run of
the same seed carry the same messages.

=========================  ==========================  =====================================
topic (default)            type                        content
=========================  ==========================  =====================================
``imu/data``               sensor_msgs/Imu             gyro rad/s, specific force m/s² (FLU,
                                                       +g on h3 at hover); no orientation
                                                       (``orientation_covariance[0] = -1``);
                                                       diagonal covariances: Table I sigma²
``tether/joint_states``    sensor_msgs/JointState      ``tether_q1``, ``tether_q2``, rad
``magnetic_field``         sensor_msgs/MagneticField   body-axes field, T
``altimeter``              sensor_msgs/Range           vertical distance PA to the platform
                                                       plane, m; ±inf outside the span
``platform/odom``          nav_msgs/Odometry           ``world`` -> ``platform``: PS and qS;
                                                       twist (REP-105) in platform axes:
                                                       R_S^T vS and the platform's rates
``sim/truth/odom``         nav_msgs/Odometry           ``tether_anchor`` -> ``base_link``:
                                                       HO - PS in ENU axes and q; twist
                                                       (REP-105) in base_link: R^T v (the
                                                       inertial velocity of HO) and w
``sim/truth/tether``       sensor_msgs/JointState      ``tether_q1``, ``tether_q2`` (rad),
                                                       ``tether_q3`` (m); velocity: rates
``sim/truth/biases``       sensor_msgs/JointState      drawn sensor errors by name, SI units,
                                                       in ``position`` (see below)
=========================  ==========================  =====================================

``sim/truth/biases`` entries (``SensorErrors.named``): ``accel_bias_{x,y,z}`` (m/s²),
``gyro_bias_{x,y,z}`` (rad/s), ``mag_bias_{x,y,z}`` (T), then the drawn noise standard
deviations ``accel_noise_std_{x,y,z}``, ``gyro_noise_std_{x,y,z}``,
``mag_noise_std_{x,y,z}``, ``encoder_noise_std_{q1,q2}`` (rad) and
``altimeter_noise_std`` (m). Biases are constant; the message repeats at
``rates.biases_hz`` so that late subscribers get it (live it is also transient-local).

Each message has a header stamp (when its sample was taken) and a delivery time (when a
driver would hand it over: the bag's log time, ``sim_node``'s publication time); they are
equal unless ``timing.<sensor>.delay_s`` delays a sensor (:mod:`tethered_ukf.sim.timing`).
:meth:`SimTopics.delivered` puts the messages of successive batches in delivery order
through a reorder buffer, so that a delayed magnetometer sample comes after the IMU
samples taken after it, as a reader of the bag or a subscriber sees it.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from tethered_ukf import bag
from tethered_ukf.sim.physics import rotation_matrix
from tethered_ukf.sim.simulator import Batch, Simulation, STREAMS
from tethered_ukf.sim.timing import DeliveryQueue

__all__ = ['CLOCK', 'SimTopics', 'TopicSpec']

#: Topic name that :meth:`SimTopics.events` gives to the clock ticks it is asked for.
CLOCK = None


@dataclass(frozen=True)
class TopicSpec:
    """One output topic: the stream it comes from, its name, type and QoS kind."""

    stream: str
    topic: str
    msgtype: str
    qos: str        # 'sensor' (best effort), 'reliable' or 'latched' (transient local)


class SimTopics:
    """
    Turns batches of a :class:`Simulation` into ``(topic, message)`` pairs per tick.

    Parameters
    ----------
    sim
        The simulation (its parameters give topics, frames and names).

    """

    def __init__(self, sim: Simulation) -> None:
        p = sim.params
        self.sim = sim
        self.specs = (
            TopicSpec('imu', p['topics.imu'], bag.IMU, 'sensor'),
            TopicSpec('encoders', p['topics.encoders'], bag.JOINT_STATE, 'sensor'),
            TopicSpec('magnetometer', p['topics.magnetometer'], bag.MAGNETIC_FIELD, 'sensor'),
            TopicSpec('altimeter', p['topics.altimeter'], bag.RANGE, 'sensor'),
            TopicSpec('platform', p['topics.platform_odom'], bag.ODOMETRY, 'reliable'),
            TopicSpec('truth_odom', p['topics.truth_odom'], bag.ODOMETRY, 'reliable'),
            TopicSpec('truth_tether', p['topics.truth_tether'], bag.JOINT_STATE, 'reliable'),
            TopicSpec('biases', p['topics.truth_biases'], bag.JOINT_STATE, 'latched'),
        )
        self.frames = {k.split('.', 1)[1]: v for k, v in p.items() if k.startswith('frames.')}
        self.encoder_names = tuple(p['encoder_joint_names'])
        self.tether_names = self.encoder_names + ('tether_q3',)
        nominal = sim.nominal_noise
        self._var = {'gyro': nominal.gyro_rad_s ** 2, 'accel': nominal.accel_m_s2 ** 2,
                     'mag': nominal.magnetometer_T ** 2, 'alt': nominal.altimeter_m ** 2}
        named = sim.errors.named()
        self._bias_names = [n for n, _ in named]
        self._bias_values = np.array([v for _, v in named])
        self._span = (p['sensors.altimeter_min_range_m'], p['sensors.altimeter_max_range_m'],
                      p['sensors.altimeter_field_of_view_rad'])
        # The platform odometry's covariance: zeros (exact) unless it is noisy; the
        # position is always exact, the angular velocity too.
        odometry = sim.platform_noise
        self._platform_cov: tuple[list[float] | None, list[float] | None] = (None, None)
        if odometry.enabled and not sim.ideal_sensors:
            self._platform_cov = ([0.0] * 3 + [odometry.attitude_std_rad ** 2] * 3,
                                  [odometry.velocity_std_m_s ** 2] * 3 + [0.0] * 3)

    def counts(self) -> dict[str, int]:
        """Messages per topic over the whole run."""
        sim = self.sim
        stream = {'truth_odom': 'truth', 'truth_tether': 'truth'}
        return {s.topic: sim.stream_count(stream.get(s.stream, s.stream)) for s in self.specs}

    def rates_hz(self) -> dict[str, int]:
        """Rate of each topic, Hz."""
        stream = {'truth_odom': 'truth', 'truth_tether': 'truth'}
        return {s.topic: self.sim.rates_hz[stream.get(s.stream, s.stream)] for s in self.specs}

    def events(self, batch: Batch, clock: bool = False
               ) -> Iterator[tuple[int, int, str | None, Any]]:
        """
        List the batch's messages in simulation order.

        Parameters
        ----------
        batch
            A batch of :meth:`Simulation.batches`.
        clock
            Also give a clock tick (topic :data:`CLOCK`, no message) first at every tick.

        Yields
        ------
        tuple
            ``(delivery_ns, stamp_ns, topic, message)``: per tick (the tick at or before
            each sample), the messages in the order of
            :data:`~tethered_ukf.sim.simulator.STREAMS`.

        """
        per_row: list[list[tuple[int, int, str | None, Any]]] = [
            [] for _ in range(len(batch.tick))]
        if clock:
            for row, stamp in enumerate(batch.stamp_ns.tolist()):
                per_row[row].append((stamp, stamp, CLOCK, None))
        for spec in self.specs:
            for row, stamp, delivery, msg in self._stream(spec, batch):
                per_row[row].append((delivery, stamp, spec.topic, msg))
        for messages in per_row:
            yield from messages

    def delivered(self, batches: Iterable[Batch], clock: bool = False
                  ) -> Iterator[tuple[int, int, str | None, Any]]:
        """
        List the messages of successive batches in delivery order.

        Messages due at the same time keep their simulation order, so without delays this
        is the order of :meth:`events`.

        Parameters
        ----------
        batches
            Consecutive batches of one run.
        clock
            Include the clock ticks (see :meth:`events`).

        Yields
        ------
        tuple
            ``(delivery_ns, stamp_ns, topic, message)``, delivery times non-decreasing.

        """
        queue = DeliveryQueue()
        for batch in batches:
            for event in self.events(batch, clock):
                queue.push(event[0], event)
            # Later batches only hold samples taken (so delivered) from this batch's end on.
            end_ns = int(batch.stamp_ns[-1]) + self.sim.tick_ns
            yield from (event for _, event in queue.pop_before(end_ns))
        yield from (event for _, event in queue.pop_before())

    def _stream(self, spec: TopicSpec, b: Batch) -> Iterator[tuple[int, int, int, Any]]:
        """Yield ``(row, stamp_ns, delivery_ns, message)`` of one topic."""
        name = spec.stream
        if name in ('truth_odom', 'truth_tether', 'biases'):
            # Truth is exact: on the tick grid, delivered at its stamp.
            for r, msg in self._truth(name, b):
                stamp = int(b.stamp_ns[r])
                yield r, stamp, stamp, msg
            return
        f = self.frames
        readings = b.readings[name]
        values = readings.values
        items = zip(readings.rows.tolist(), readings.stamp_ns.tolist(),
                    readings.delivery_ns.tolist())
        if name == 'imu':
            gyro_cov, accel_cov = [self._var['gyro']] * 3, [self._var['accel']] * 3
            for i, (r, stamp, delivery) in enumerate(items):
                yield r, stamp, delivery, bag.imu_message(
                    stamp, f['imu'], values[i, :3], values[i, 3:], gyro_cov, accel_cov)
        elif name == 'encoders':
            for i, (r, stamp, delivery) in enumerate(items):
                yield r, stamp, delivery, bag.joint_state_message(
                    stamp, f['encoders'], self.encoder_names, values[i])
        elif name == 'magnetometer':
            cov = [self._var['mag']] * 3
            for i, (r, stamp, delivery) in enumerate(items):
                yield r, stamp, delivery, bag.magnetic_field_message(
                    stamp, f['magnetometer'], values[i], cov)
        elif name == 'altimeter':
            low, high, fov = self._span
            for i, (r, stamp, delivery) in enumerate(items):
                yield r, stamp, delivery, bag.range_message(
                    stamp, f['altimeter'], values[i], low, high, fov, self._var['alt'])
        elif name == 'platform':
            position, quaternion = values[:, 0:3], values[:, 3:7]
            # REP-105: the twist in the child frame, here the platform's own axes.
            v_platform = _rotate_inverse(quaternion, values[:, 7:10])
            w_platform = _rotate_inverse(quaternion, values[:, 10:13])
            pose_cov, twist_cov = self._platform_cov
            for i, (r, stamp, delivery) in enumerate(items):
                yield r, stamp, delivery, bag.odometry_message(
                    stamp, f['world'], f['platform'], position[i], quaternion[i],
                    v_platform[i], w_platform[i], pose_cov, twist_cov)
        else:  # pragma: no cover - specs and streams are both defined in this package
            raise AssertionError(f'unknown stream {name!r}; streams: {STREAMS}')

    def _truth(self, name: str, b: Batch) -> Iterator[tuple[int, Any]]:
        f = self.frames
        stamps = b.stamp_ns
        rows = b.readings['biases' if name == 'biases' else 'truth'].rows
        if name == 'truth_odom':
            rel = b.position_m - b.platform.position_m
            # R^T v: the inertial velocity of HO in body axes (REP-105 twist frame).
            q = b.quaternion
            v_body = _rotate_inverse(q, b.velocity_m_s)
            for r in rows.tolist():
                yield r, bag.odometry_message(stamps[r], f['anchor'], f['base_link'], rel[r],
                                              q[r], v_body[r], b.rates_rad_s[r])
        elif name == 'truth_tether':
            t = b.tether
            pos = np.column_stack([t.q1_rad, t.q2_rad, t.q3_m])
            vel = np.column_stack([t.q1_rate_rad_s, t.q2_rate_rad_s, t.q3_rate_m_s])
            for r in rows.tolist():
                yield r, bag.joint_state_message(stamps[r], f['base_link'], self.tether_names,
                                                 pos[r], vel[r])
        elif name == 'biases':
            for r in rows.tolist():
                yield r, bag.joint_state_message(stamps[r], f['base_link'], self._bias_names,
                                                 self._bias_values)
        else:  # pragma: no cover - specs and streams are both defined in this package
            raise AssertionError(f'unknown stream {name!r}; streams: {STREAMS}')


def _rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum('nji,nj->ni', rotation_matrix(q), v)
