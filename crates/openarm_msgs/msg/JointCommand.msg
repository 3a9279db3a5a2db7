# MIT command for one arm, for the autonomous mode. The robot node's safety
# layer clamps and checks it before any motor sees it.
# header.stamp: when the command was computed (UNIX clock); header.frame_id: the arm.
std_msgs/Header header
uint64 seq
string[] name
# rad
float64[] position
# rad/s
float64[] velocity
# N m/rad, 0..500
float64[] kp
# N m s/rad, 0..5
float64[] kd
# feed-forward torque, N m
float64[] effort
