"""
Simulator of the tethered helicopter: the ground truth for every evaluation of the filter.

Independent of the filter's process model: a 6-DOF rigid body with rotor thrust and
torques through actuator lags, drag, optional wind, a constant-tension tether to a moving
platform, a cascaded hover controller on the true state, and the paper's sensors. A run
starts trimmed in the wind of t=0 (:mod:`tethered_ukf.sim.trim`).

``tethered-ukf simulate`` (:mod:`tethered_ukf.sim.command`) writes a run to a rosbag2
bag; ``sim_node`` publishes it live. Both step the same :class:`Simulation`.
"""

from tethered_ukf.lazy_names import lazy_names

# Imported when first asked for: the simulator pulls in scipy (0.8 s), and the commands
# that only check a scenario's or the simulator's parameters (sim.parameters) must not
# wait for it before they print an error.
_LAZY = {'load_scenario_parameters': 'parameters', 'load_sim_parameters': 'parameters',
         'SCENARIO_PARAMS': 'parameters', 'SIM_PARAMS': 'parameters', 'Scenario': 'scenario',
         'Batch': 'simulator', 'Simulation': 'simulator', 'SimulationError': 'simulator'}

__getattr__, __dir__ = lazy_names(__name__, _LAZY, globals())


__all__ = ['Batch', 'SCENARIO_PARAMS', 'SIM_PARAMS', 'Scenario', 'Simulation',
           'SimulationError', 'load_scenario_parameters', 'load_sim_parameters']
