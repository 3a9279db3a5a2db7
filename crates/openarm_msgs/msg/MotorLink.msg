# Link statistics of one motor.
string name
uint64 commands_sent
uint64 replies
uint64 late_replies
uint64 missed
float64 miss_rate
bool stale
