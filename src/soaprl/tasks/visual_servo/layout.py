"""The visual-servo env's array layouts: full state, kernel parameters, screen axes."""

# --- full simulator state, ``info["state"]``: the observation is its prefix ---------------
STATE_FIELDS = (
    "x", "y", "xdot", "ydot",  # observation (clipped normalized image coordinates)
    "q0", "q1", "q2", "q3", "q4", "q5", "q6",  # joint angles (rad)
    "step",  # steps since reset
    "target_u", "target_v", "target_du", "target_dv",  # target on the screen (m, m/s)
    "in_view",  # 1.0 when the target projects inside the frame in front of the camera
    "x_raw", "y_raw", "depth",  # unclipped image coordinates, depth Z (m)
)
S_X, S_Y, S_XD, S_YD = 0, 1, 2, 3
S_Q = 4
S_STEP = 11
S_TU, S_TV, S_TDU, S_TDV = 12, 13, 14, 15
S_IN_VIEW, S_XRAW, S_YRAW, S_DEPTH = 16, 17, 18, 19
STATE_SIZE = len(STATE_FIELDS)
OBS_SIZE = 4

# --- kernel parameter vector layout --------------------------------------------------------
P_DT = 0
P_QMAX = 1  # 7 joint limits (rad)
P_QDOT = 8  # 7 joint speeds at |a| = 1 (rad/s), already scaled
P_TOOL = 15  # 16: flange -> camera, row-major 4x4
P_TANX, P_TANY = 31, 32
P_CENTER, P_U, P_V = 33, 36, 39  # screen center, unit u and v axes (base frame)
PARAMS_SIZE = 42

#: Screen axes in the base frame: u to the robot's right (-y), v up (+z).
SCREEN_U = (0.0, -1.0, 0.0)
SCREEN_V = (0.0, 0.0, 1.0)
