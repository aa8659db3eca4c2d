# State of one agent at one lockstep control step.
# Published by the leader on /leader/state (agent 0), by the plant on
# /follower_{j}/measurement and by follower j on /follower_{j}/state (agent j).

# Simulation time of this sample (seconds since the start of the run).
builtin_interfaces/Time stamp
# Lockstep step index: the sample belongs to control step `step` (0, 1, 2, ...).
uint64 step
# Agent id: 0 is the leader, j >= 1 is follower j.
uint32 agent
# State x_{j,1..n} of the agent (for the leader (y_0, y_0', ...)); its length is
# the state dimension n of the scenario.
float64[] x
