# Boreas after 2021-09-21 and Boreas-RT (Navtech RAS6): 0.04381 m bins, stamp = middle.
/**:
  ros__parameters:
    radar:
      layout: azimuth_rows
      metadata_columns: 11
      range_resolution: 0.04381
      range_offset: 0.0
      scan_period: 0.25
      stamp: middle
      azimuth_direction: cw
      azimuth_offset: 0.0
