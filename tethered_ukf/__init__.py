"""
SR-UKF attitude and tether-relative position estimation for a tethered helicopter.

The maths layers (:mod:`tethered_ukf.srukf`, :mod:`tethered_ukf.model`, the estimator and
the simulator) import no rclpy; only :mod:`tethered_ukf.nodes` does.
"""

__version__ = '0.1.0'
