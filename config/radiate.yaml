# RADIATE (Navtech CTS350-X, 576 bins of 0.173611 m, no metadata; Velodyne HDL-32E, x to the right, y forward; arrival stamps; no IMU, no odometry)
/**:
  ros__parameters:
    radar: {layout: range_rows, metadata_columns: 0, range_resolution: 0.173611, range_offset: 0.0,
      scan_period: 0.25, stamp: end, azimuth_direction: cw, azimuth_offset: 0.0, min_range: 0.0,
      max_range: 0.0, encoder_size: 5600}
    odometry: {source: lidar}
    lidar: {scan_period: 0.1, stamp: end, rotation: cw, min_range: 2.5, z_min: -1.5,
      z_max: 3.0}
    bev: {size: 300, resolution: 0.5}
    calibration: {time_offset_window: 0.3}
