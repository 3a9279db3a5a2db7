# The standard ROS 2 type, so Foxglove and ROS 2 tools show the image.
# header.stamp: the capture time (the kernel's capture timestamp of a V4L2
# frame, on the UNIX clock; the sampling instant of a simulated view);
# header.frame_id: the camera's optical frame.
std_msgs/Header header
# "jpeg" or "png".
string format
uint8[] data
