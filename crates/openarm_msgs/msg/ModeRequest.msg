# Ask the robot node for a mode. The answer comes in ModeState.
uint8 IDLE=0
uint8 HOLD=1
uint8 TELEOP=2
uint8 AUTONOMOUS=3
uint8 ESTOP=4
# Clear a latched e-stop (the node goes to IDLE).
uint8 RESET=5
std_msgs/Header header
# Chosen by the requester; echoed in ModeState.last_request_id.
uint64 request_id
uint8 mode
# Who asks (console, cli, policy, ...).
string requester
