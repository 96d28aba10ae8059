# The carried object at one step of a coopctrl run (coopctrl_msgs/msg/ObjectState), world axes.

std_msgs/Header header

# the simulated time [s], exactly as the run's clock had it (the stamp is it rounded to ns)
float64 time

# the object's centre of mass [m] and its rotation matrix R_o, row by row
float64[3] position
float64[9] rotation

# its twist: linear [m/s] then angular [rad/s] velocity
float64[6] twist

# the largest grasp position error [m], as the run last measured it
float64 grasp_error
