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
# The MIT gains the node uses for this arm (teleop and hold), per motor:
# what a client commanding it should send.
float64[] kp
float64[] kd
# The joint range the node's safety layer holds every command to, per
# motor (J1..J7 from the kinematic model, the gripper from the node's
# configuration), rad.
float64[] joint_lower_rad
float64[] joint_upper_rad
# The bound on |kp (p - q)| + |kd (v - dq)| + |tau_ff| of every command the
# node sends this arm, per motor (its role's limit), N m.
float64[] command_torque_limit_nm
