# State of one agent at one lockstep control step.
# Published by the plant on /leader/state (agent 0), /follower_{j}/state and
# /follower_{j}/measurement (agent j).

# Simulation time of this sample (seconds since the start of the run).
builtin_interfaces/Time stamp
# Lockstep step index: the sample belongs to control step `step` (0, 1, 2, ...).
uint64 step
# Agent id: 0 is the leader, j >= 1 is follower j.
uint32 agent
# State vector of the agent; its length is the state dimension of the scenario.
float64[] x
