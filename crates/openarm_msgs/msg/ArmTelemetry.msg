# The policy's view of one arm.
string arm
# Motion-centric frame R_t, row-major 3x3, in the robot base frame.
float64[9] frame_rotation
# Softmax gates over the 16 translation prototypes.
float64[16] translation_gates
# Softmax gates over the 16 rotation prototypes.
float64[16] rotation_gates
# Axis (0 = x, 1 = y, 2 = z) of R_t carrying most of the predicted translation.
uint8 dominant_axis
