# Health of the robot node, published at a low rate (e.g. 10 Hz).
std_msgs/Header header
# Cycle snapshots the node could not hand to its publisher (queue full):
# published streams skip those cycles (a sequence gap).
uint64 snapshots_dropped
openarm_msgs/BusHealth[] buses
