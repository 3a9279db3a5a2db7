# All CAN frames of one bus in one control cycle, for CAN-level replay.
std_msgs/Header header
string bus
uint64 seq
openarm_msgs/CanFrame[] frames
