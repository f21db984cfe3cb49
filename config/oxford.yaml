# Oxford Radar RobotCar (Navtech CTS350-X): 400 rows x (11 metadata + 3768 bins), stamp = start.
/**:
  ros__parameters:
    radar:
      layout: azimuth_rows
      metadata_columns: 11
      range_resolution: 0.0438
      range_offset: 0.0
      scan_period: 0.25
      stamp: start
      azimuth_direction: cw
      azimuth_offset: 0.0
