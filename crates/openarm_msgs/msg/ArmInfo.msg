# One arm as the robot node runs it.
string name
# leader | follower
string role
# left | right
string side
string interface
bool fd
string[] motor_names
# Damiao motor types (DM8009, DM4340, ...).
string[] motor_types
# Scaling limits read from each motor (PMAX rad, VMAX rad/s, TMAX N m).
float64[] position_limit_rad
float64[] velocity_limit_rad_s
float64[] torque_limit_nm
