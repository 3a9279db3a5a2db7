# Health of one arm's bus and control loop.
uint8 ACTIVE=0
uint8 WARNING=1
uint8 PASSIVE=2
uint8 BUS_OFF=3
string arm
string interface
uint64 cycles
uint64 overruns
float64 period_p50_us
float64 period_p99_us
float64 period_max_us
uint8 bus_state
uint64 frames_sent
uint64 frames_received
uint64 error_frames
uint64 unmatched_frames
openarm_msgs/MotorLink[] motors
# Active faults, human-readable ("j4 (0x04): over-current (0xA)").
string[] faults
