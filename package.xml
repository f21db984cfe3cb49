<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>radar_lidar_calib</name>
  <version>0.1.0</version>
  <description>
    Targetless online 3-DOF (x, y, yaw) extrinsic calibration between a spinning imaging radar
    (Navtech-style polar scans) and a spinning LiDAR: bird's-eye views, deskewing, CycleGAN
    radar-to-LiDAR translation and image registration.
  </description>
  <maintainer email="dev@radar-lidar-calib.invalid">radar_lidar_calib developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- pip-only (no rosdep keys on Jazzy): torch, gtsam, rosbags, tqdm, matplotlib,
       scikit-image, kiss-icp. Install them with `pip install -r` of setup.py's install_requires
       (see README, "In a ROS 2 workspace"). -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
