"""Index layout of the plant state vector (docs/architecture.md). Plain ints: numba folds them."""
R = 0        # r^R, vehicle position NED [m], 3
V = 3        # v^R, vehicle velocity NED [m/s], 3
Q = 6        # q, attitude quaternion B->I, scalar first, 4
W = 10       # omega^IB in B [rad/s], 3
ROTOR = 13   # rotor speed magnitudes omega_i [rad/s], 6
RB = 19      # r^Q, balloon position NED [m], 3
VB = 22      # v^Q, balloon velocity NED [m/s], 3
N_STATE = 25
N_ROTORS = 6
