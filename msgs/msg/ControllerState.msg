# Internal state of follower j's controller after computing step `step`.
# Published on /follower_{j}/controller_state for recording and diagnostics;
# no node's control law depends on it.

# Simulation time of the step.
builtin_interfaces/Time stamp
# Lockstep step index.
uint64 step
# Id of the follower (j >= 1).
uint32 agent
# Consensus/backstepping errors z_{j,1..n} (paper (3.3), (3.4)).
float64[] z
# Virtual controls alpha_{j,1..n-1} ((4.7), (4.23)).
float64[] alpha
# Command-filter outputs zeta_{j,1..n-1} ((3.5)), values used at this step.
float64[] zeta
# Adaptive estimates chi_hat_{j,1..n} ((4.9), (4.25), (4.34)), values used at this step.
float64[] chi_hat
# Control input u produced at this step (same value as the Control message).
float64 u
# In-link sources (0 = leader, k = follower k) whose step message arrived in time.
uint32[] active_links
# In-link sources that were down: a scheduled drop or loss, or the dropped_links parameter
# (held or left out per the link policy). A late source is in neither list.
uint32[] dropped_links
# Cumulative number of deadline misses of this controller since start.
uint64 deadline_misses
