# Published by the policy node with every inference step.
std_msgs/Header header
uint64 chunk_index
float64 inference_latency_s
openarm_msgs/ArmTelemetry[] arms
# Empty while the policy commands the followers; otherwise why it stopped
# commanding (the model, IK, stale observations): the node's watchdog holds.
string error
