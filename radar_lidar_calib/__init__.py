"""Targetless 3-DOF radar-LiDAR extrinsic calibration."""
__version__ = "0.1.0"
