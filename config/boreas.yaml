# Boreas (Navtech CIR304-H) before 2021-09-21: 0.0596 m bins, stamp = middle, -0.31 m offset.
/**:
  ros__parameters:
    radar:
      layout: azimuth_rows
      metadata_columns: 11
      range_resolution: 0.0596
      range_offset: -0.31
      scan_period: 0.25
      stamp: middle
      azimuth_direction: cw
      azimuth_offset: 0.0
