# The standard ROS 2 type: a pinhole camera's calibration.
std_msgs/Header header
uint32 height
uint32 width
# "plumb_bob" (k1 k2 t1 t2 k3) or "" when d is empty.
string distortion_model
float64[] d
# Intrinsics, row-major 3x3: fx 0 cx / 0 fy cy / 0 0 1.
float64[9] k
# Rectification, row-major 3x3 (identity for a monocular camera).
float64[9] r
# Projection, row-major 3x4.
float64[12] p
uint32 binning_x
uint32 binning_y
sensor_msgs/RegionOfInterest roi
