# Published by the policy node with every inference step.
std_msgs/Header header
uint64 chunk_index
float64 inference_latency_s
openarm_msgs/ArmTelemetry[] arms
# Empty while the policy commands the followers; otherwise why it stopped
# commanding (the model, IK, stale observations): the node's watchdog holds.
string error
# The instruction it acts on, and every instruction its checkpoint knows.
string task
string[] tasks
# The last PolicyTask seen (0: none yet), and why it was refused (empty:
# accepted, the policy acts on it from its next step).
uint64 last_request_id
string last_request_reason
