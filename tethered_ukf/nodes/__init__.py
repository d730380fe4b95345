"""Thin rclpy adapters; the only modules of the package that import rclpy."""
