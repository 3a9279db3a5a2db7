# State of one arm (7 joints + gripper), one message per control cycle.
# header.stamp: receive time (UNIX clock) of the newest CAN feedback frame
# of the cycle; header.frame_id: the arm (left_leader, right_follower, ...).
std_msgs/Header header
# Increments by one per published message of this arm; a gap is a drop.
uint64 seq
# Joint names in order: j1..j7, gripper.
string[] name
# rad
float64[] position
# rad/s
float64[] velocity
# N m (motor-side torque; gripper in motor units)
float64[] effort
# MOSFET temperature per motor, degrees C
uint8[] temperature_mos_c
# Coil (rotor) temperature per motor, degrees C
uint8[] temperature_rotor_c
# Damiao status nibble per motor: 0 disabled, 1 enabled, 8..14 a fault
# (over-voltage, under-voltage, over-current, MOSFET over-temperature, coil
# over-temperature, communication lost, overload); 255: no feedback from
# this motor yet (not a motor code: the node's own)
uint8[] status
# Receive time (UNIX clock) of each motor's last feedback frame
builtin_interfaces/Time[] received_at
