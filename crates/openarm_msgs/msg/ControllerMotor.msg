# One motor of a ControllerArm: the driver's mapping ranges, last decoded
# state and link counters.
float64 p_max_rad
float64 v_max_rad_s
float64 t_max_nm
bool has_state
float64 position_rad
float64 velocity_rad_s
float64 torque_nm
uint8 temperature_mos_c
uint8 temperature_rotor_c
uint8 status
uint64 received_at_ns
uint64 commands_sent
uint64 replies
uint64 late_replies
uint64 missed
uint64 malformed
uint64 id_mismatches
bool has_last_reply
uint64 last_reply_at_ns
# A command was sent whose answer has not come yet.
bool awaiting
