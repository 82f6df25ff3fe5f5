"""Balloon point mass: net buoyancy with envelope weight (43)-(44) and drag (45)."""
from numba import njit

from . import param_layout as P


@njit(cache=True, error_model="numpy")
def net_lift(temp, pres, rho, g, p):
    """Upward force [N]: displaced gas minus helium (44) minus envelope weight (43).

    m_Bal = 0.06 kg is the inertia of envelope plus helium (eq. 11); the weights are in here.
    """
    rho_he = pres / (p[P.R_HE] * temp)
    return (rho - rho_he) * p[P.B_VOL] * g - p[P.B_RHO_ENV] * p[P.B_SURF] * g
