"""Test-wide set-up: isolate DDS traffic and keep BLAS single-threaded."""

import os

# Before any test imports numpy or rclpy: one BLAS thread, and DDS traffic confined to
# this machine and to a domain of this test run, so parallel runs never cross.
os.environ.setdefault('OMP_NUM_THREADS', '1')
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_DOMAIN_ID'] = str(1 + os.getpid() % 100)
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
