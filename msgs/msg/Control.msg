# Control input computed by one follower for one lockstep step.
# Published by follower j on /follower_{j}/control and applied by the plant.

# Simulation time of the step this input is for.
builtin_interfaces/Time stamp
# Lockstep step index the input belongs to (the step of the state it was computed from).
uint64 step
# Id of the follower that computed the input (j >= 1).
uint32 agent
# Scalar control input u_j(step).
float64 u
