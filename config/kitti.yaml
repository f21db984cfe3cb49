# KITTI (Velodyne HDL-64E at 1.73 m): no time field; points are stored counter-clockwise from the front.
/**:
  ros__parameters:
    lidar:
      scan_period: 0.1
      stamp: start
      rotation: ccw
      start_azimuth: 0.0
      z_min: -1.2
      z_max: 3.0
