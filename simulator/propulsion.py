"""Six rotors: thrust (36), drag torque (37), gyroscopic moment (38), PT1 actuators (39)-(40)."""
import math

from numba import njit

from . import param_layout as P


@njit(cache=True, error_model="numpy")
def rotor_command(u_sq, p):
    """omega_c,i = sqrt(omega_c,i^2), eq. (40), limited to what the motor can do."""
    w = math.sqrt(u_sq) if u_sq > 0.0 else 0.0
    return min(max(w, p[P.W_MIN]), p[P.W_MAX])


@njit(cache=True, error_model="numpy")
def rotor_speed_rate(w_cmd, w, p):
    """PT1 actuator, eq. (39); speeds are stored as magnitudes so eps_act cancels."""
    return (w_cmd - w) / p[P.T_PT1]


@njit(cache=True, error_model="numpy")
def forces_moments(rotor_w, rotor_wdot, wx, wy, rho, p):
    """Total propulsive force (z_B only) and moment in B, eqs. (34)-(38).

    Thrust acts along -z_B (R_PiB = R_x(pi)). The drag torque on the body is +eps k_M w^2 z_B
    (eq. 37 expressed in B, matching B_M of eq. 49). The rotors' angular momentum
    h = -J_zz eps w z_B enters the body as -(dh/dt + omega x h): this is the physically
    consistent sign of eq. (38) (docs/errata.md, erratum 13).
    """
    k_t = rho * p[P.K_T_SHAPE]
    k_m = rho * p[P.K_M_SHAPE]
    jr = p[P.J_ROTOR]
    fz = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    h_spin = 0.0     # sum eps_i w_i
    h_spin_dot = 0.0
    for i in range(6):
        w2 = rotor_w[i] * rotor_w[i]
        thrust = k_t * w2
        eps = p[P.ROTOR_SPIN + i]
        x = p[P.ROTOR_X + i]
        y = p[P.ROTOR_Y + i]
        fz -= thrust
        # r_i x (0, 0, -T)
        mx -= thrust * y
        my += thrust * x
        mz += eps * k_m * w2
        h_spin += eps * rotor_w[i]
        h_spin_dot += eps * rotor_wdot[i]
    # gyroscopic coupling and spin-up reaction, eq. (38)
    mx += wy * jr * h_spin
    my -= wx * jr * h_spin
    mz += jr * h_spin_dot
    return fz, mx, my, mz
