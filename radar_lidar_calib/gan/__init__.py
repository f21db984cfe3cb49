"""CycleGAN radar-to-LiDAR BEV translation (paper §3.3, §4.1-4.2): networks, data, training, export, evaluation."""
