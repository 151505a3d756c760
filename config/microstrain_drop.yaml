# The real MicroStrain drop test of ../shared/data/real/ (see README, "Lab data in"), as
# imported with --start 2.27: the record then starts at the quietest 0.2 s of the hand-held
# still period, so the bias window is at the start (the initial attitude is the attitude at
# the first sample). 1 kHz data: CFC 100 at most.
/**:
  ros__parameters:
    initial_orientation_mode: level
    bias_window_s: [0.0, 0.2]
    accel_cfc: 60.0
    gyro_cfc: 100.0
