# One coopctrl controller at one step of a run (coopctrl_msgs/msg/ControllerState).
# Vectors are world axes; a pose error is a position [m] then a rotation vector [rad].

std_msgs/Header header

# x_o (-) x_d: the object's pose error with respect to this controller's desired pose
# (the leader's path x_dl, a follower's estimate x_df)
float64[6] pose_error

# that desired pose x_d: position [m] and rotation matrix, row by row (exactly; the topic
# desired_pose carries it as a PoseStamped for viewers)
float64[3] desired_position
float64[9] desired_rotation

# a follower's normalized estimation error e/rho (24); NaN for the leader and for
# estimators without performance bounds
float64[6] xi

# a follower's performance bound rho(t) (21) [m, rad]; NaN likewise
float64[6] rho

# the largest |tau_j| / limit_j of the torque this controller commanded
float64 effort_ratio

# readings the controller's guards replaced so far (dropouts and spikes)
uint32 sensor_faults

# whether the controller is in its safe mode (it then ignores its wrist sensor)
bool safe_mode
