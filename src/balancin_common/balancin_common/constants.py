"""Physical constants shared by every balancin package (SI units)."""

#: Standard gravity g_n [m/s^2] (CGPM 1901): the "g" of IMU datasheets and the
#: default gravity magnitude of the simulator and the filters.
STANDARD_GRAVITY = 9.80665
