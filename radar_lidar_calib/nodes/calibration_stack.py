"""calibration_stack: trajectory_node, radar_bev_node, lidar_bev_node and the calibration node in
one process and one executor, for machines without ``ros2 launch``. Takes the same ROS arguments
(``--ros-args --params-file F -r from:=to``); every node reads the parameter file."""
from __future__ import annotations

from .calibration_node import CalibrationNode
from .common import main_for
from .lidar_bev_node import LidarBevNode
from .radar_bev_node import RadarBevNode
from .trajectory_node import TrajectoryNode

NODES = (TrajectoryNode, RadarBevNode, LidarBevNode, CalibrationNode)


def main(argv=None) -> int:
    return main_for(list(NODES), argv, "calibration_stack", free_payloads=True)
