"""ros2 launch radar_lidar_calib calibration.launch.py [params_file:=F] [use_sim_time:=true]

The four nodes of the calibration as separate processes, each reading the parameter file
(default: the package's config/default.yaml). Without ``ros2 launch`` use ``calibration_stack``.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

EXECUTABLES = ("trajectory_node", "radar_bev_node", "lidar_bev_node", "calibration_node")


def generate_launch_description():
    default = os.path.join(get_package_share_directory("radar_lidar_calib"), "config", "default.yaml")
    params = LaunchConfiguration("params_file")
    sim_time = LaunchConfiguration("use_sim_time")
    nodes = [Node(package="radar_lidar_calib", executable=exe, output="screen",
                  parameters=[params, {"use_sim_time": sim_time}]) for exe in EXECUTABLES]
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default, description="ROS 2 parameter file"),
        DeclareLaunchArgument("use_sim_time", default_value="false", description="follow /clock"),
        *nodes,
    ])
