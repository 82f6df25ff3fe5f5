"""The 9-DoF plant of paper Sect. 2: propulsion, balloon, rope, contact, conservation, RK4 order."""
import math

import numpy as np
import pytest

from simulator import param_layout as P
from simulator import plant
from simulator import state_layout as S
from simulator.atmosphere import atmosphere, gravity
from simulator.balloon import net_lift
from simulator.params import load_vehicle
from simulator.rotation import quat_from_euler

DT = 1e-3
NO_WIND = np.zeros(3)


@pytest.fixture(scope="module")
def vp():
    return load_vehicle()


@pytest.fixture(scope="module")
def p(vp):
    return plant.pack(vp)


def _lift(h, p):
    T, pres, rho = atmosphere(h, p)
    return net_lift(T, pres, rho, gravity(h, p), p)


def hover_state(p, z=-10.0):
    """Vehicle level at z, balloon straight above at the rope's equilibrium stretch."""
    x = np.zeros(S.N_STATE)
    x[S.R + 2] = z
    x[S.Q] = 1.0
    stretch = 0.0
    for _ in range(5):                       # lift at the balloon's own height
        stretch = _lift(p[P.H0] - (z - p[P.L0] - stretch), p) / p[P.K_SP]
    x[S.RB + 2] = z - p[P.L0] - stretch
    return x


def hover_command(x, p):
    """Equal rotor speeds that carry the vehicle's weight minus the balloon's pull."""
    h = p[P.H0] - x[S.R + 2]
    _, _, rho = atmosphere(h, p)
    _, _, _, tension, *_ = plant.rope_outputs(x, p)
    thrust = p[P.MASS] * gravity(h, p) - tension
    return thrust / (6 * rho * p[P.K_T_SHAPE])


def test_thrust_coefficient_matches_controller_constant(vp, p):
    _, _, rho = atmosphere(vp.site.takeoff_height_m - 1.0, p)
    assert rho * p[P.K_T_SHAPE] == pytest.approx(vp.propulsion.k_T_N_s2, rel=0.03)
    assert rho * p[P.K_M_SHAPE] == pytest.approx(vp.propulsion.k_M_Nm_s2, rel=0.03)


def test_rotor_geometry_agrees_with_B_M_of_eq_49(vp, p):
    """Each rotor alone gives the moment column of B_M (eq. 49) with the plant's own k_T, k_M."""
    x = hover_state(p)
    h = p[P.H0] - x[S.R + 2]
    _, _, rho = atmosphere(h, p)
    k_t, k_m, l = rho * p[P.K_T_SHAPE], rho * p[P.K_M_SHAPE], vp.multicopter.arm_length_m
    s3 = math.sqrt(3.0) / 2.0
    B_M = np.array([[-k_t * l, -0.5 * k_t * l, 0.5 * k_t * l, k_t * l, 0.5 * k_t * l, -0.5 * k_t * l],
                    [0.0, s3 * k_t * l, s3 * k_t * l, 0.0, -s3 * k_t * l, -s3 * k_t * l],
                    [k_m, -k_m, k_m, -k_m, k_m, -k_m]])
    from simulator.propulsion import forces_moments
    for i in range(6):
        w = np.zeros(6)
        w[i] = 1.0
        fz, mx, my, mz = forces_moments(w, np.zeros(6), 0.0, 0.0, rho, p)
        assert fz == pytest.approx(-k_t)
        np.testing.assert_allclose([mx, my, mz], B_M[:, i], rtol=1e-12, atol=1e-18)


def test_pt1_actuator(p):
    x = hover_state(p)
    u = np.full(6, 500.0**2)
    y = plant.rk4_steps(x, u, NO_WIND, p, DT, int(round(p[P.T_PT1] / DT)))
    np.testing.assert_allclose(y[S.ROTOR:S.ROTOR + 6], 500.0 * (1 - math.exp(-1)), rtol=1e-6)
    # commands beyond 6000 rpm saturate in the motor
    y = plant.rk4_steps(x, np.full(6, 1e9), NO_WIND, p, DT, 2000)
    np.testing.assert_allclose(y[S.ROTOR:S.ROTOR + 6], p[P.W_MAX], rtol=1e-6)


def test_hover_with_balloon_stays_put(p):
    x = hover_state(p)
    w_hover = math.sqrt(hover_command(x, p))
    assert 5500 < w_hover * 30 / math.pi < 5800        # near 5650 rpm of 6000 (erratum 7)
    x[S.ROTOR:S.ROTOR + 6] = w_hover
    y = plant.rk4_steps(x, np.full(6, w_hover**2), NO_WIND, p, DT, 10_000)
    assert np.max(np.abs(y[S.R:S.R + 3] - x[S.R:S.R + 3])) < 1e-3
    assert np.max(np.abs(y[S.RB:S.RB + 3] - x[S.RB:S.RB + 3])) < 1e-3
    assert np.max(np.abs(y[S.W:S.W + 3])) < 1e-9


def test_balloon_net_lift(p):
    h = p[P.H0] - 10.0
    lift = _lift(h, p)
    assert lift == pytest.approx(0.185, abs=0.005)     # (0.0176 * 5.51 - 0.0472) * 3.73 N
    x = hover_state(p)
    x[S.RB + 2] = x[S.R + 2] - 2.0                     # slack rope: balloon free
    xd = plant.derivative(x, np.zeros(6), NO_WIND, p)
    hq = p[P.H0] - x[S.RB + 2]
    assert xd[S.VB + 2] == pytest.approx(-_lift(hq, p) / p[P.B_MASS], rel=1e-12)


def test_slack_rope_gives_no_force(p):
    x = hover_state(p)
    x[S.RB:S.RB + 3] = x[S.R:S.R + 3] + np.array([1.0, -2.0, -3.0])   # 3.7 m < l0
    x[S.VB:S.VB + 3] = [0.5, 0.0, -1.0]
    _, _, _, tension, *_ = plant.rope_outputs(x, p)
    assert tension == 0.0
    p_off = p.copy()
    p_off[P.ROPE_ON] = 0.0
    np.testing.assert_array_equal(plant.derivative(x, np.zeros(6), NO_WIND, p),
                                  plant.derivative(x, np.zeros(6), NO_WIND, p_off))


def test_rope_conserves_total_momentum(p):
    """The rope forces on the two bodies are equal and opposite (and so is their damping)."""
    x = hover_state(p)
    x[S.RB:S.RB + 3] = x[S.R:S.R + 3] + np.array([3.0, 2.0, -6.0])    # taut, stretched 2 m
    x[S.V:S.V + 3] = [0.3, -0.2, 0.1]
    x[S.VB:S.VB + 3] = [-0.4, 0.5, -0.6]
    x[S.Q:S.Q + 4] = quat_from_euler(0.1, -0.2, 0.3)
    p_off = p.copy()
    p_off[P.ROPE_ON] = 0.0
    u = np.full(6, 550.0**2)
    d_on = plant.derivative(x, u, NO_WIND, p)
    d_off = plant.derivative(x, u, NO_WIND, p_off)
    dp = p[P.MASS] * (d_on - d_off)[S.V:S.V + 3] + p[P.B_MASS] * (d_on - d_off)[S.VB:S.VB + 3]
    rope_force = p[P.MASS] * np.linalg.norm((d_on - d_off)[S.V:S.V + 3])
    assert rope_force > 0.5
    assert np.max(np.abs(dp)) < 1e-13 * rope_force + 1e-15


def _free_flight_params(p):
    q = p.copy()
    q[P.DRAG_ON] = 0.0
    q[P.ROPE_DAMP_ON] = 0.0
    q[P.CONTACT_ON] = 0.0
    return q


def _energy(x, p):
    """Kinetic + gravity potential (exact for g ~ 1/(r_M+h)^2) + buoyancy potential + spring."""
    m, mb = p[P.MASS], p[P.B_MASS]
    w = x[S.W:S.W + 3]
    kin = 0.5 * m * x[S.V:S.V + 3] @ x[S.V:S.V + 3] + 0.5 * mb * x[S.VB:S.VB + 3] @ x[S.VB:S.VB + 3]
    kin += 0.5 * (p[P.JX] * w[0]**2 + p[P.JY] * w[1]**2 + p[P.JZ] * w[2]**2)
    g0, rm, h0 = p[P.G0], p[P.R_M], p[P.H0]
    h, hq = h0 - x[S.R + 2], h0 - x[S.RB + 2]
    grav = -m * g0 * rm * rm / (rm + h)
    # buoyancy potential -int_{h0}^{hq} lift dh by 40-point Gauss-Legendre
    nodes, weights = np.polynomial.legendre.leggauss(40)
    mid, half = 0.5 * (hq + h0), 0.5 * (hq - h0)
    buoy = -half * sum(wt * _lift(mid + half * nd, p) for nd, wt in zip(nodes, weights))
    length = np.linalg.norm(x[S.RB:S.RB + 3] - x[S.R:S.R + 3])
    spring = 0.5 * p[P.K_SP] * max(0.0, length - p[P.L0]) ** 2
    return kin + grav + buoy + spring


def _tumbling_throw(p):
    x = hover_state(p, z=-50.0)
    x[S.RB + 2] -= 1.5                      # rope stretched: it oscillates undamped
    x[S.RB] += 2.0
    x[S.V + 2] = -100.0                     # thrown up: apex ~1.35 km up, back by ~54 s
    x[S.VB + 2] = -100.0
    x[S.W:S.W + 3] = [0.4, -0.3, 0.8]       # tumbling rigid body
    return x


def test_energy_conserved_in_free_flight(p):
    """Rotors stopped; drag, rope damping, wind and contact off; 60 s."""
    q = _free_flight_params(p)
    x = _tumbling_throw(q)
    e0 = _energy(x, q)
    e_scale = 0.5 * q[P.MASS] * 100.0**2
    drift = 0.0
    quat_err = 0.0
    for _ in range(60):
        x = plant.rk4_steps(x, np.zeros(6), NO_WIND, q, DT, 1000)
        drift = max(drift, abs(_energy(x, q) - e0))
        quat_err = max(quat_err, abs(np.linalg.norm(x[S.Q:S.Q + 4]) - 1.0))
    assert drift < 1e-7 * e_scale
    assert quat_err < 1e-10


def test_rotor_angular_momentum_is_conserved_with_the_body(p):
    """Gyroscopic moment, eq. (38), with the sign that conserves body + rotor angular momentum."""
    q = _free_flight_params(p)
    q[P.ROPE_ON] = 0.0
    q[P.K_T_SHAPE] = 0.0                    # no aerodynamics: only the rotors' inertia acts
    q[P.K_M_SHAPE] = 0.0
    x = hover_state(q)
    speeds = np.array([600.0, 200.0, 600.0, 200.0, 600.0, 200.0])
    x[S.ROTOR:S.ROTOR + 6] = speeds
    x[S.W:S.W + 3] = [0.5, -0.2, 0.1]

    def momentum(x):
        J = np.array([q[P.JX], q[P.JY], q[P.JZ]])
        spin = q[P.ROTOR_SPIN:P.ROTOR_SPIN + 6]
        h_b = np.array([0.0, 0.0, -q[P.J_ROTOR] * spin @ x[S.ROTOR:S.ROTOR + 6]])
        return plant.dcm(x[S.Q:S.Q + 4]) @ (J * x[S.W:S.W + 3] + h_b)

    L0 = momentum(x)
    y = plant.rk4_steps(x, speeds**2, NO_WIND, q, DT, 5000)
    assert np.linalg.norm(y[S.W:S.W + 3] - x[S.W:S.W + 3]) > 1e-3    # the coupling does act
    np.testing.assert_allclose(momentum(y), L0, atol=1e-9)


def test_rk4_is_fourth_order(p):
    q = _free_flight_params(p)
    x = _tumbling_throw(q)
    x[S.V + 2] = x[S.VB + 2] = -2.0
    x[S.RB + 2] += 1.3                      # rope stays taut: the slack kink would cost order
    T = 2.0

    def run(dt):
        return plant.rk4_steps(x, np.zeros(6), NO_WIND, q, dt, int(round(T / dt)))

    ref = run(T / 8000)
    errs = [np.max(np.abs(run(dt) - ref)) for dt in (0.02, 0.01, 0.005)]
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    for r in ratios:
        assert 13.0 < r < 19.0, (errs, ratios)


def test_resting_vehicle_does_not_drift_or_sink(vp, p):
    x = plant.initial_state(vp)
    y = plant.rk4_steps(x, np.zeros(6), NO_WIND, p, DT, 10_000)
    sink = y[S.R + 2] - x[S.R + 2]
    assert 0.0 < sink < 1e-3                              # static sink of the contact spring
    assert np.max(np.abs(y[S.R:S.R + 2])) < 1e-9          # no horizontal drift
    assert np.max(np.abs(y[S.V:S.V + 3])) < 1e-6
    z_mid = y[S.R + 2]
    y2 = plant.rk4_steps(y, np.zeros(6), NO_WIND, p, DT, 10_000)
    assert abs(y2[S.R + 2] - z_mid) < 1e-6                # settled, not sinking further


def test_lift_off_when_thrust_exceeds_weight(vp, p):
    x = plant.initial_state(vp)
    x = plant.rk4_steps(x, np.zeros(6), NO_WIND, p, DT, 10_000)   # balloon has settled
    below = 0.95 * hover_command(x, p)
    y = plant.rk4_steps(x, np.full(6, below), NO_WIND, p, DT, 3000)
    assert abs(y[S.R + 2] - x[S.R + 2]) < 1e-3            # not enough thrust: stays down
    y = plant.rk4_steps(x, np.full(6, p[P.W_MAX] ** 2), NO_WIND, p, DT, 3000)
    assert y[S.R + 2] < x[S.R + 2] - 0.3                  # full thrust: climbs away
    assert y[S.V + 2] < -0.3
    assert np.max(np.abs(y[S.R:S.R + 2])) < 1e-9          # straight up, symmetric


def test_wind_drags_the_balloon_downwind(p):
    x = hover_state(p)
    x[S.RB + 2] = x[S.R + 2] - 2.0                        # slack rope: only lift and drag
    d0 = plant.derivative(x, np.zeros(6), NO_WIND, p)
    d1 = plant.derivative(x, np.zeros(6), np.array([0.0, 2.0, 0.0]), p)
    a = (d1 - d0)[S.VB:S.VB + 3]
    rho = atmosphere(p[P.H0] - x[S.RB + 2], p)[2]
    expected = 0.5 * rho * p[P.B_SREF] * -p[P.B_CD] * 2.0 * 2.0 / p[P.B_MASS]
    np.testing.assert_allclose(a, [0.0, expected, 0.0], rtol=1e-9, atol=1e-12)
    assert (d1 - d0)[S.V + 1] > 0.0                       # and the vehicle body downwind too
