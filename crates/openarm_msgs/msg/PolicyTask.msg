# Choose the instruction the policy node acts on (console, CLI). It must be
# one of the checkpoint's tasks (PolicyTelemetry.tasks); the answer comes in
# PolicyTelemetry (last_request_id, last_request_reason).
std_msgs/Header header
# Chosen by the requester; echoed in PolicyTelemetry.last_request_id.
uint64 request_id
string task
# Who asks (console, cli, ...).
string requester
