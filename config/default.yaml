# radar_lidar_calib parameters (read by the nodes with --ros-args --params-file, and by the CLI).
# Defaults describe the paper's platform (MulRan: Navtech CIR204-H radar, Ouster OS1-64).
/**:
  ros__parameters:
    bev:
      size: 300                  # px (rows = cols)
      resolution: 0.5            # m per px: 300 px = 150 m
      radar_propagation: forward # forward (paper, sec. 3.1) | backward
    radar:
      layout: range_rows         # azimuth_rows | range_rows
      metadata_columns: 0        # 0 | 11 (Navtech: int64 time, uint16 encoder, flag)
      range_resolution: 0.0595238  # m per bin
      range_offset: 0.0          # m
      scan_period: 0.25          # s
      stamp: end                 # start | middle | end of the sweep
      azimuth_direction: cw      # seen from above
      azimuth_offset: -0.0101229 # rad (-0.58 deg): REP 103 angle of the first azimuth
      min_range: 0.0             # m
      max_range: 0.0             # m, 0 = all bins
      encoder_size: 5600
    calibration:
      initial_guess: []          # [x, y, yaw] (m, rad) of T_lidar_radar from CAD; [] searches every yaw
      fixed: []                  # [z, roll, pitch] (m, rad) of the radar in the LiDAR frame from CAD; [] unknown
      fixed_std: [0.02, 0.0087, 0.0087]  # their standard deviations (m, rad) in the published covariance
      yaw_window: 3.14159265     # rad, yaw search half-width around the initial guess
      search_window: 1.5         # m, (x, y) search half-width around each pair's start
      min_score: 0.05            # pairs with a lower registration score (NCC) are rejected
      max_lever_arm: 10.0        # m, the bootstrap takes only a mounting with |x| and |y| within this;
                                 # phase correlation's translation only within this + search_window
      estimate_time_offset: true # estimate the radar's stamp lateness with x, y, yaw
      time_offset: 0.0           # s, radar stamp minus the true time of its data (start, or fixed value)
      time_offset_window: 0.1    # s, believed within +- this of time_offset (outside: reported, not clamped)
      translator: none           # cyclegan | none | median | gaussian | cnn | cfar (radar BEV before registration)
      model: ""                  # TorchScript translator; "" with cyclegan = the shipped generator
      translator_guard: true     # a learned translator's pair that lost the structure: registered on the raw radar
      method: mi                 # mi (phase correlation, then mutual information) | phase
    base_frame: base_link        # the body frame the odometry describes
    lidar_frame: lidar           # parent frame of the published extrinsic
    radar_frame: radar           # child frame of the published extrinsic
    imu:
      mount: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # [x, y, z, roll, pitch, yaw] m, rad in base_frame
      gyro_noise: 0.0002         # rad/s/sqrt(Hz), white noise density (trajectory fusion)
      accel_noise: 0.002         # m/s^2/sqrt(Hz)
      gyro_bias_walk: 0.00002    # rad/s^2/sqrt(Hz)
      accel_bias_walk: 0.0002    # m/s^3/sqrt(Hz)
      gravity: 9.80665           # m/s^2, along -z of the odometry frame
    odometry:
      source: topic              # topic (lidar if none within 1 s) | lidar (KISS-ICP) | none
      rotation_sigma: 0.01       # rad, prior on each odometry pose
      translation_sigma: 0.05    # m
      lidar_max_range: 100.0     # m, LiDAR odometry: farther points unused
      lidar_voxel_size: 0.0      # m, LiDAR odometry's voxel (0: lidar_max_range / 80)
    deskew:
      enabled: true              # false: use the scans as they are
      time_resolution: 0.0001    # s, point-time bins for deskewing
    pairing:
      t_max: 0.05                # s, largest header-stamp difference of a radar/LiDAR pair
      queue_size: 8              # scans per sensor waiting for a partner
      reorder_window: 1.0        # s, wait for out-of-order arrivals (topics drift apart under load)
      calibrating_period: 0.0    # s between the pairs the nodes register while calibrating, after the first
                                 # statistics.min_pairs and while no change builds (0: every pair)
      watch_period: 0.5          # s between them once converged, watching for a change (0: every pair)
      suspect: 4.0               # scatters off the estimate past which a pair brings every pair back
    lidar:
      mount: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # [x, y, z, roll, pitch, yaw] m, rad in base_frame
      scan_period: 0.1           # s (only for clouds without a time field)
      stamp: start               # start | end (only for clouds without a time field)
      rotation: cw               # cw (Ouster, Velodyne) | ccw (only for clouds without a time field)
      start_azimuth: 3.14159265  # rad (only for clouds without a time field)
      z_min: -1.2                # m, LiDAR frame: drop the ground
      z_max: 3.0                 # m
      min_range: 2.0             # m: drop the vehicle itself
      max_range: 0.0             # m, 0 = no limit
      bev_mode: density          # density | occupancy | intensity | height
      bev_saturation: 8.0        # points per cell for a full-scale density pixel
    change:                      # the watch for a knocked or re-mounted radar (docs/design.md)
      enabled: true              # a change closes the segment at its change point; the estimate starts again
      threshold: 25.0            # windowed GLR statistic (chi-square units, per axis) that is a change
      window: 60                 # accepted pairs looked back over for the change point
      clip: 6.0                  # the largest residual (per-pair scatters) one pair counts with
      rejected_threshold: 20.0   # nats of the CUSUM on pairs left out far off: back to the full bootstrap
      start_pairs: 40            # accepted pairs of a segment before it is tested
      lags: 20                   # pairs of serial correlation in the long-run variance
      lag_behind: 40             # the newest pairs left out of that variance
      long_run: 9.0              # long-run variance factor assumed, and the least believed
      hold: 0.25                 # share of the threshold past which the reference is held (nothing accepted)
      known: 1.5                 # tested while the standard errors are within 1.5 times the convergence limits
      moving: 0.5                # m/s: slower pairs (standing still: one scene again and again) are not tested
      confirm_pairs: 40          # accepted pairs after an alarm that confirm it or undo it
      confirm: 4.0               # their statistic against the old estimate below which the alarm is undone
    node:
      max_pending_pairs: 2       # pairs waiting for registration; when full the oldest is dropped (counted)
      registration_workers: 2    # registration worker processes, each registering one pair at a time
      state_file: ""             # YAML the estimate is saved to and restored from; "" = none
      state_period: 30.0         # s between periodic saves of the state file
      state_file_policy: move_aside  # unreadable or foreign state file: move_aside (start fresh) | strict (stop)
      publish_tf_static: true    # /tf_static when tf2_msgs is importable
      publish: accepted          # accepted (restored or CAD, then converged ones) | running (every estimate) on ~/extrinsic
      debug_images: true         # radar, translated, LiDAR and overlay BEV images
      diagnostics_period: 1.0    # s between /diagnostics messages
      sensor_qos: sensor_data    # sensor_data (best effort) | reliable
      trajectory_topic: trajectory  # trajectory_node's fused odometry (the BEV nodes read trajectory/batch)
      input: bev                 # calibration_node: bev (the BEV nodes + trajectory_node) | scans (raw topics, alone)
