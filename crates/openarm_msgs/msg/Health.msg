# Health of the robot node, published at a low rate (e.g. 10 Hz).
std_msgs/Header header
openarm_msgs/BusHealth[] buses
