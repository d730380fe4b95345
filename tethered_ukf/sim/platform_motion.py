"""
The platform S (ground vehicle or ship deck) carrying the tether anchor PS.

The anchor moves along a commanded trajectory: an initial position plus a sum of moves,
each a quintic ``s(u) = 10u³ - 15u⁴ + 6u⁵`` over its duration, so position, velocity and
acceleration are continuous and every move starts and ends at rest. Optional sinusoidal
heave, roll and pitch make a ship deck. The platform frame S has its origin at PS and is
``Rz(heading) Ry(pitch) Rx(roll)`` from the world frame (ENU): ``s1`` forward, ``s3`` up.

:meth:`PlatformTrajectory.position` is scalar and fast: the integrator calls it four
times per step. :meth:`PlatformTrajectory.sample` is vectorised over times, for outputs.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import math
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ['PlatformState', 'PlatformTrajectory', 'quintic']


def quintic(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Smooth unit step and its first two derivatives with respect to ``u``.

    Parameters
    ----------
    u
        Normalised time; clipped to [0, 1].

    Returns
    -------
    tuple
        ``s, ds/du, d²s/du²``: 0 before the move, 1 after, zero slope and curvature at
        both ends.

    """
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    s = u ** 3 * (10.0 + u * (-15.0 + 6.0 * u))
    ds = 30.0 * u ** 2 * (1.0 - u) ** 2
    dds = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    return s, ds, dds


@dataclass(frozen=True)
class PlatformState:
    """
    Platform states at ``n`` instants (world frame, ENU).

    ``quaternion`` is scalar-first ``[w, x, y, z]``, S to world; ``angular_velocity`` is in
    world axes, rad/s.
    """

    position_m: np.ndarray          # (n, 3)
    velocity_m_s: np.ndarray        # (n, 3)
    acceleration_m_s2: np.ndarray   # (n, 3)
    quaternion: np.ndarray          # (n, 4)
    angular_velocity_rad_s: np.ndarray  # (n, 3)


class PlatformTrajectory:
    """
    Commanded motion of the anchor PS and of the platform frame S.

    Parameters
    ----------
    initial_position_m
        PS at time 0, world ENU.
    step_times_s
        Start time of each move.
    step_offsets_m
        ``(n_steps, 3)`` displacement of each move, world ENU.
    step_duration_s
        Duration of every move.
    heading_rad
        Constant platform heading about n3.
    roll_amplitude_rad, roll_period_s, pitch_amplitude_rad, pitch_period_s
        Sinusoidal deck attitude (zero amplitude: none).
    heave_amplitude_m, heave_period_s
        Sinusoidal vertical motion of PS.

    """

    def __init__(self, initial_position_m: Any, step_times_s: Any = (),
                 step_offsets_m: Any = (), step_duration_s: float = 2.0,
                 heading_rad: float = 0.0, roll_amplitude_rad: float = 0.0,
                 roll_period_s: float = 8.0, pitch_amplitude_rad: float = 0.0,
                 pitch_period_s: float = 6.0, heave_amplitude_m: float = 0.0,
                 heave_period_s: float = 10.0) -> None:
        self.initial_position_m = np.asarray(initial_position_m, dtype=float).reshape(3)
        self.step_times_s = np.asarray(step_times_s, dtype=float).reshape(-1)
        self.step_offsets_m = np.asarray(step_offsets_m, dtype=float).reshape(-1, 3)
        if len(self.step_offsets_m) != len(self.step_times_s):
            raise ValueError(f'{len(self.step_times_s)} step times but '
                             f'{len(self.step_offsets_m)} step offsets')
        if step_duration_s <= 0.0:
            raise ValueError('step_duration_s must be positive')
        self.step_duration_s = float(step_duration_s)
        self.heading_rad = float(heading_rad)
        self.roll = (float(roll_amplitude_rad), 2.0 * math.pi / float(roll_period_s))
        self.pitch = (float(pitch_amplitude_rad), 2.0 * math.pi / float(pitch_period_s))
        self.heave = (float(heave_amplitude_m), 2.0 * math.pi / float(heave_period_s))
        # Plain floats for the scalar path, which runs four times per physics step.
        self._p0 = tuple(self.initial_position_m.tolist())
        self._steps = tuple((t, tuple(o)) for t, o in
                            zip(self.step_times_s.tolist(), self.step_offsets_m.tolist()))

    @classmethod
    def from_scenario(cls, scenario: Mapping[str, Any]) -> PlatformTrajectory:
        """
        Build the trajectory from scenario parameters (:data:`SCENARIO_PARAMS`).

        Parameters
        ----------
        scenario
            Validated scenario values (degrees are converted to radians here).

        Returns
        -------
        PlatformTrajectory
            The platform motion of the scenario.

        """
        rad = math.radians
        return cls(scenario['platform.initial_position_m'],
                   scenario['platform.step_times_s'],
                   np.reshape(scenario['platform.step_offsets_m'], (-1, 3)),
                   scenario['platform.step_duration_s'],
                   rad(scenario['platform.heading_deg']),
                   rad(scenario['platform.roll_amplitude_deg']),
                   scenario['platform.roll_period_s'],
                   rad(scenario['platform.pitch_amplitude_deg']),
                   scenario['platform.pitch_period_s'],
                   scenario['platform.heave_amplitude_m'],
                   scenario['platform.heave_period_s'])

    @property
    def is_static(self) -> bool:
        """Whether PS never moves (no steps and no heave)."""
        return not self._steps and self.heave[0] == 0.0

    def position(self, t: float) -> tuple[float, float, float]:
        """
        Anchor PS at time ``t`` (s), world ENU, as plain floats (the integrator's path).

        Parameters
        ----------
        t
            Simulation time in s.

        Returns
        -------
        tuple
            ``(x, y, z)`` in m.

        """
        x, y, z = self._p0
        duration = self.step_duration_s
        for start, (dx, dy, dz) in self._steps:
            if t <= start:
                continue
            u = (t - start) / duration
            s = 1.0 if u >= 1.0 else u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
            x += s * dx
            y += s * dy
            z += s * dz
        amplitude, omega = self.heave
        if amplitude:
            z += amplitude * math.sin(omega * t)
        return x, y, z

    def sample(self, t: Any) -> PlatformState:
        """
        Platform state at the times ``t`` (s), vectorised.

        Parameters
        ----------
        t
            Times in s, any shape that flattens to ``(n,)``.

        Returns
        -------
        PlatformState
            Positions, velocities, accelerations, attitudes and angular velocities.

        """
        t = np.asarray(t, dtype=float).reshape(-1)
        n = t.size
        pos = np.tile(self.initial_position_m, (n, 1))
        vel = np.zeros((n, 3))
        acc = np.zeros((n, 3))
        duration = self.step_duration_s
        for start, offset in zip(self.step_times_s, self.step_offsets_m):
            s, ds, dds = quintic((t - start) / duration)
            pos += s[:, None] * offset
            vel += (ds / duration)[:, None] * offset
            acc += (dds / duration ** 2)[:, None] * offset
        amplitude, omega = self.heave
        pos[:, 2] += amplitude * np.sin(omega * t)
        vel[:, 2] += amplitude * omega * np.cos(omega * t)
        acc[:, 2] -= amplitude * omega ** 2 * np.sin(omega * t)

        roll_a, roll_w = self.roll
        pitch_a, pitch_w = self.pitch
        roll = roll_a * np.sin(roll_w * t)
        roll_rate = roll_a * roll_w * np.cos(roll_w * t)
        pitch = pitch_a * np.sin(pitch_w * t)
        pitch_rate = pitch_a * pitch_w * np.cos(pitch_w * t)
        yaw = np.full(n, self.heading_rad)
        # R = Rz(yaw) Ry(pitch) Rx(roll): scipy's intrinsic 'ZYX' with angles (yaw, pitch,
        # roll). With a constant yaw, the body rates are [roll', pitch' cos(roll),
        # -pitch' sin(roll)]; rotate them to world axes.
        rotation = Rotation.from_euler('ZYX', np.column_stack([yaw, pitch, roll]))
        body_rates = np.column_stack([roll_rate, pitch_rate * np.cos(roll),
                                      -pitch_rate * np.sin(roll)])
        omega_world = rotation.apply(body_rates)
        xyzw = rotation.as_quat()
        wxyz = np.column_stack([xyzw[:, 3], xyzw[:, :3]])
        return PlatformState(pos, vel, acc, wxyz, omega_world)
