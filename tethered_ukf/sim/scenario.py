"""
Scenarios: what happens during a simulated flight.

A scenario file (``config/experiment1.yaml``, section ``scenario``; schema
:data:`~tethered_ukf.sim.parameters.SCENARIO_PARAMS`) gives the duration, the initial
tether, the platform moves, the yaw reference, the wind and how the helicopter is
controlled. Platform moves are in world ENU axes with the platform heading east by
default, so "forward" is +x (east), "left" +y (north) and "up" +z.

The shipped scenarios are the paper's (DESIGN §7): ``experiment1`` (50 s, hover on
truth feedback while the platform steps 2 m forward, left and up; yaw reference 10° then
-10°), ``experiment2`` (70 s, the same moves, the helicopter keeping the tether vertical
on the estimate's feedback) and ``hover`` (static).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import math
import os
from typing import Any

import numpy as np

from tethered_ukf.sim.parameters import load_scenario_parameters
from tethered_ukf.sim.platform_motion import PlatformTrajectory

__all__ = ['Scenario', 'YawReference']


class YawReference:
    """
    Piecewise-constant yaw reference with quintic blends between values.

    Parameters
    ----------
    initial_rad
        Reference before the first change.
    times_s
        Start of each change.
    values_rad
        Value after each change.
    transition_s
        Duration of each blend (0: steps).

    """

    def __init__(self, initial_rad: float, times_s: Any = (), values_rad: Any = (),
                 transition_s: float = 1.0) -> None:
        self.initial_rad = float(initial_rad)
        self.changes = tuple(zip((float(t) for t in times_s), (float(v) for v in values_rad)))
        self.transition_s = float(transition_s)

    def __call__(self, t: float) -> float:
        """
        Yaw reference at time ``t`` (s), rad.

        Parameters
        ----------
        t
            Simulation time, s.

        Returns
        -------
        float
            rad.

        """
        yaw = previous = self.initial_rad
        for start, value in self.changes:
            if t < start:
                break
            u = 1.0 if self.transition_s <= 0.0 else min((t - start) / self.transition_s, 1.0)
            yaw += (value - previous) * u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
            previous = value
        return yaw


@dataclass(frozen=True)
class Scenario:
    """A validated scenario, SI units and radians."""

    name: str
    description: str
    duration_s: float
    feedback: str
    reference: str
    tether_length_m: float
    initial_yaw_rad: float
    yaw_reference: YawReference
    platform: PlatformTrajectory
    wind_mean_m_s: np.ndarray
    wind_gust_std_m_s: np.ndarray
    wind_time_constant_s: float
    parameters: Mapping[str, Any]

    @classmethod
    def load(cls, scenario: str | os.PathLike,
             overrides: Mapping[str, Any] | None = None) -> Scenario:
        """
        Read a scenario file.

        Parameters
        ----------
        scenario
            A shipped name (``experiment1``) or a path.
        overrides
            Dotted name -> value applied after the file.

        Returns
        -------
        Scenario
            The scenario.

        Raises
        ------
        tethered_ukf.config.ConfigError
            No such scenario, or a bad value.

        """
        return cls.from_parameters(load_scenario_parameters(scenario, overrides))

    @classmethod
    def from_parameters(cls, p: Mapping[str, Any]) -> Scenario:
        """
        Build from validated scenario parameters.

        Parameters
        ----------
        p
            Values of :data:`SCENARIO_PARAMS` (plus ``name``).

        Returns
        -------
        Scenario
            The scenario.

        """
        rad = math.radians
        yaw0 = rad(p['initial.yaw_deg'])
        yaw = YawReference(yaw0, p['yaw_reference.times_s'],
                           [rad(v) for v in p['yaw_reference.values_deg']],
                           p['yaw_reference.transition_s'])
        return cls(p.get('name', 'scenario'), p['description'], p['duration_s'],
                   p['feedback'], p['reference'], p['initial.tether_length_m'], yaw0, yaw,
                   PlatformTrajectory.from_scenario(p), np.array(p['wind.mean_m_s']),
                   np.array(p['wind.gust_std_m_s']), p['wind.gust_time_constant_s'],
                   dict(p))
