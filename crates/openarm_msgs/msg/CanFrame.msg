# One CAN frame as seen by the robot node.
uint8 RX=0
uint8 TX=1
uint8 FLAG_EXTENDED=1
uint8 FLAG_FD=2
uint8 FLAG_BRS=4
uint8 FLAG_ERROR=8
# Receive time (RX) or send time (TX), UNIX clock.
builtin_interfaces/Time stamp
uint8 direction
uint32 id
uint8 flags
uint8[] data
