"""
Simulator of the tethered helicopter: the ground truth for every evaluation of the filter.

Independent of the filter's process model: a 6-DOF rigid body with rotor thrust and
torques through actuator lags, drag, optional wind, a constant-tension tether to a moving
platform, a cascaded hover controller on the true state, and the paper's sensors. A run
starts trimmed in the wind of t=0 (:mod:`tethered_ukf.sim.trim`).

``tethered-ukf simulate`` (:mod:`tethered_ukf.sim.command`) writes a run to a rosbag2
bag; ``sim_node`` publishes it live. Both step the same :class:`Simulation`.
"""

from tethered_ukf.sim.parameters import (load_scenario_parameters, load_sim_parameters,
                                         SCENARIO_PARAMS, SIM_PARAMS)
from tethered_ukf.sim.scenario import Scenario
from tethered_ukf.sim.simulator import Batch, Simulation, SimulationError

__all__ = ['Batch', 'SCENARIO_PARAMS', 'SIM_PARAMS', 'Scenario', 'Simulation',
           'SimulationError', 'load_scenario_parameters', 'load_sim_parameters']
