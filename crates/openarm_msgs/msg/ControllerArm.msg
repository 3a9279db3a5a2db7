# One bus of a ControllerSnapshot.
uint8 FAULT_NONE=0
uint8 FAULT_MOTOR=1
uint8 FAULT_STALE=2
uint8 FAULT_BUS_OFF=3
uint8 FAULT_REMOTE_SILENT=4
string name
# The pose held in hold mode.
float64[8] hold_rad
# The last autonomous command (MIT targets per motor) and when it arrived.
bool has_command
float64[8] command_position_rad
float64[8] command_velocity_rad_s
float64[8] command_kp
float64[8] command_kd
float64[8] command_torque_nm
uint64 command_received_at_ns
# The safety layer: last rate-limited target and last position sent.
bool has_target
float64[8] target_rad
float64[8] sent_rad
# A RESET's clear-error + enable is due at the start of the next cycle.
bool clear_pending
# The feedback the controller last saw.
float64[8] feedback_position_rad
float64[8] feedback_velocity_rad_s
bool feedback_valid
uint8 fault
uint8 fault_motor
uint8 fault_status
# The driver: frames that matched no motor, and each motor.
uint64 unmatched_frames
openarm_msgs/ControllerMotor[] motors
