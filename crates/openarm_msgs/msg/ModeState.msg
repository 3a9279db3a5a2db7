# The robot node's mode, published on change and periodically.
uint8 IDLE=0
uint8 HOLD=1
uint8 TELEOP=2
uint8 AUTONOMOUS=3
uint8 ESTOP=4
std_msgs/Header header
uint8 mode
# Mode being ramped into (== mode when no transition is running).
uint8 target_mode
# 0..1 progress of the aligning ramp into target_mode.
float64 transition_progress
uint64 last_request_id
bool last_request_accepted
# Why the last request was refused (empty when accepted).
string last_request_reason
# Control cycle in which this state took effect (the CanFrames.seq of that
# cycle; 0 = before the first cycle). Lets a replay apply a mode change at
# the cycle where it happened.
uint64 cycle
