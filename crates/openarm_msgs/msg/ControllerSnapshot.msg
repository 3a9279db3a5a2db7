# Everything a fresh robot node needs to continue from the end of control
# cycle `cycle` exactly as the live node did: the controller's state, the
# safety layer's targets, the arms' last feedback and the drivers' motor
# state. The node answers the `node/controller_snapshot` query with it at a
# cycle boundary; the collector records it at the start of every episode,
# so a CAN replay of the episode can start at cycle + 1. Times (the *_at_ns
# fields) are UNIX nanoseconds on the scale of every stamp the node
# publishes (CanFrame.stamp, ArmState.received_at): the clock a CAN replay
# runs on.
uint32 FORMAT_VERSION=1
std_msgs/Header header
uint32 format_version
# The last cycle run (CanFrames.seq of its frames); the replay resumes at cycle + 1.
uint64 cycle
# Loop clock at the start of that cycle.
uint64 cycle_started_at_ns
# The node's time origin: UNIX nanoseconds and clock nanoseconds of one
# instant. The node's query answer has its times on the UNIX scale, so
# there the two are equal.
uint64 time_origin_unix_ns
uint64 time_origin_loop_ns
# ModeState constants.
uint8 mode
uint8 target_mode
float64 ramp_start_error_rad
float64 transition_progress
bool stop_latched
string latched_stop_reason
uint64 last_request_id
bool last_request_accepted
string last_request_reason
uint64 state_version
# One per bus, in the configuration's order.
openarm_msgs/ControllerArm[] arms
