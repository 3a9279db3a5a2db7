# What the robot node runs: answered on openarm/<robot>/node/info.
std_msgs/Header header
string robot
# openarm_stack version of the node binary.
string software_version
# openarm_msgs schema version.
uint32 schema_version
float64 rate_hz
# State streams are published every `publish_divisor` cycles.
uint32 publish_divisor
# OpenArm version of the kinematic model (v10 | v20).
string model
# The node's whole configuration, as TOML.
string config_toml
openarm_msgs/ArmInfo[] arms
