# Internal state of follower j's controller after computing step `step`.
# Published on /follower_{j}/controller_state for recording and diagnostics;
# no node's control law depends on it.

# Simulation time of the step.
builtin_interfaces/Time stamp
# Lockstep step index.
uint64 step
# Id of the follower (j >= 1).
uint32 agent
# Controller state vector z.
float64[] z
# Adaptive gains / weights alpha.
float64[] alpha
# Auxiliary state zeta.
float64[] zeta
# Estimate chi_hat (e.g. of the leader's state).
float64[] chi_hat
# Control input u produced at this step (same value as the Control message).
float64 u
# Ids of the neighbor agents whose data was received and used at this step.
uint32[] active_links
# Ids of the neighbor agents whose data was missing or rejected at this step.
uint32[] dropped_links
# Cumulative number of deadline misses of this controller since start.
uint64 deadline_misses
