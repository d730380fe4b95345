"""
Simulator of the tethered helicopter: the ground truth for every evaluation of the filter.

Independent of the filter's process model: a 6-DOF rigid body with rotor thrust and
torques through actuator lags, drag, optional wind, a constant-tension tether to a moving
platform, a cascaded hover controller on the true state, and the paper's sensors. A run
starts trimmed in the wind of t=0 (:mod:`tethered_ukf.sim.trim`).

``tethered-ukf simulate`` (:mod:`tethered_ukf.sim.command`) writes a run to a rosbag2
bag; ``sim_node`` publishes it live. Both step the same :class:`Simulation`.
"""

from importlib import import_module
from typing import Any

# Imported when first asked for: the simulator pulls in scipy (0.8 s), and the commands
# that only check a scenario's or the simulator's parameters (sim.parameters) must not
# wait for it before they print an error.
_LAZY = {'load_scenario_parameters': 'parameters', 'load_sim_parameters': 'parameters',
         'SCENARIO_PARAMS': 'parameters', 'SIM_PARAMS': 'parameters', 'Scenario': 'scenario',
         'Batch': 'simulator', 'Simulation': 'simulator', 'SimulationError': 'simulator'}


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(f'.{_LAZY[name]}', __name__), name)
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


__all__ = ['Batch', 'SCENARIO_PARAMS', 'SIM_PARAMS', 'Scenario', 'Simulation',
           'SimulationError', 'load_scenario_parameters', 'load_sim_parameters']
