"""Wind scenarios (simulator/scenario.py and its models): formulas, statistics, files, overrides."""
import math
from pathlib import Path

import numpy as np
import pytest

from simulator import plant
from simulator import state_layout as S
from simulator.gusts import gust_velocity, one_minus_cosine
from simulator.params import load_vehicle
from simulator.scenario import SCENARIO_DIR, Gust, Scenario, ScenarioError, load_scenario
from simulator.slope_wind import MARS_HOUR_S, slope_strength
from simulator.turbulence import TurbulenceFilter, low_altitude_scales
from simulator.wind_field import ScenarioWind, body_winds_into
from simulator.wind_profile import pack_profile, profile_factor

VP = load_vehicle()
P = plant.pack(VP)
FILES = sorted(SCENARIO_DIR.glob("*.toml"))


# --- the models match their formulas ---------------------------------------------------------
def test_one_minus_cosine_gust_values():
    d = 40.0
    x = np.array([-5.0, 0.0, 10.0, 20.0, 40.0, 60.0, 80.0, 100.0])
    pulse = one_minus_cosine(x, d, 0.0)
    expected = [0.0, 0.0, 0.5 * (1 - math.cos(math.pi / 4)), 0.5, 1.0, 0.5, 0.0, 0.0]
    np.testing.assert_allclose(pulse, expected, atol=1e-15)
    step = one_minus_cosine(x, d, math.inf)                   # MIL-F-8785C: ramp, then stays
    np.testing.assert_allclose(step, [0, 0, expected[2], 0.5, 1, 1, 1, 1], atol=1e-15)
    held = one_minus_cosine(np.array([40.0, 50.0, 60.0, 70.0, 80.0]), d, 20.0)
    np.testing.assert_allclose(held, [1.0, 1.0, 1.0, 0.5 * (1 + math.cos(math.pi / 4)), 0.5], atol=1e-15)


def test_gust_in_time_through_the_reference_airspeed():
    g = Gust(amplitude_m_s=4.0, length_m=30.0, start_s=2.0, direction_deg=90.0, elevation_deg=30.0)
    t = np.array([1.0, 2.0, 2.0 + 15.0 / 5.0, 2.0 + 30.0 / 5.0, 2.0 + 60.0 / 5.0, 20.0])
    v = gust_velocity(t, [g], airspeed_m_s=5.0)               # x = V (t - t_start)
    mag = 4.0 * np.array([0.0, 0.0, 0.5, 1.0, 0.0, 0.0])
    c30, s30 = math.cos(math.radians(30)), math.sin(math.radians(30))
    np.testing.assert_allclose(v, mag[:, None] * [0.0, c30, -s30], atol=1e-12)   # east, upwards
    tt = np.arange(0.0, 30.0, 0.01)                           # held and step gusts, sample for sample
    for hold in (12.0, math.inf):
        h = Gust(amplitude_m_s=2.0, length_m=30.0, start_s=2.0, direction_deg=0.0, hold_m=hold)
        np.testing.assert_allclose(gust_velocity(tt, [h], 5.0)[:, 0],
                                   2.0 * one_minus_cosine(5.0 * (tt - 2.0), 30.0, hold), atol=1e-12)


def test_log_and_power_profiles_at_chosen_heights():
    log = pack_profile("log", 10.0, 0.01, 0.0)
    for h in (0.5, 2.0, 10.0, 25.0):
        assert profile_factor(h, log) == pytest.approx(math.log(h / 0.01) / math.log(10.0 / 0.01), rel=1e-14)
    assert profile_factor(0.005, log) == 0.0 and profile_factor(-1.0, log) == 0.0   # at or below z0
    power = pack_profile("power", 10.0, 0.01, 1 / 7)
    for h in (1.0, 10.0, 20.0):
        assert profile_factor(h, power) == pytest.approx((h / 10.0) ** (1 / 7), rel=1e-14)
    assert profile_factor(0.0, power) == 0.0
    assert profile_factor(123.0, pack_profile("uniform", 10.0, 0.01, 0.0)) == 1.0


def test_each_body_gets_the_profile_at_its_own_height():
    prof = pack_profile("log", 10.0, 0.01, 0.0)
    x = plant.initial_state(VP)
    x[S.R + 2], x[S.RB + 2] = -5.0, -20.0                     # vehicle at 5 m, balloon at 20 m
    row = np.array([0.0, -18.0, 0.0, 0.5, 0.25, -0.1])        # mean at 10 m, uniform part
    w6 = np.empty(6)
    body_winds_into(x, row, prof, w6)
    fr, fq = math.log(500.0) / math.log(1000.0), math.log(2000.0) / math.log(1000.0)
    np.testing.assert_allclose(w6, [0.5, 0.25 - 18 * fr, -0.1, 0.5, 0.25 - 18 * fq, -0.1], rtol=1e-14)


def test_plant_takes_one_wind_for_both_or_one_per_body():
    rng = np.random.default_rng(4)
    x = plant.initial_state(VP) + rng.normal(size=S.N_STATE) * 0.2
    x[S.ROTOR:S.ROTOR + 6] = 500.0
    u = np.full(6, 2.5e5)
    w3 = np.array([1.0, -3.0, 0.2])
    one = plant.derivative(x, u, w3, P)
    assert np.array_equal(plant.derivative(x, u, np.r_[w3, w3], P), one)    # same wind: bit for bit
    other = plant.derivative(x, u, np.r_[w3, w3 + [0.0, -5.0, 0.0]], P)
    assert np.array_equal(other[:S.RB], one[:S.RB])                         # the vehicle's own drag: unchanged
    assert other[S.VB + 1] < one[S.VB + 1]                                  # the balloon pushed westwards


def test_slope_wind_diurnal_sign_and_extremes():
    lt = np.array([14.0, 2.0, 10.0, 20.0, 4.0])
    s = slope_strength(lt, 20.0, 10.0, 14.0)
    assert s[0] == pytest.approx(20.0) and s[1] == pytest.approx(-10.0)     # +U_up at the peak, -U_down 12 h on
    assert s[2] > 0 and s[3] > 0 and s[4] < 0                               # day upslope, night downslope
    sc = load_scenario(SCENARIO_DIR / "slope_winds.toml")
    day = ScenarioWind(sc.with_overrides({"slope.local_time_h": 14.0}), 1e-3).block(1)[0]
    night = ScenarioWind(sc.with_overrides({"slope.local_time_h": 2.0}), 1e-3).block(1)[0]
    up = np.array([math.cos(math.radians(270)), math.sin(math.radians(270)), 0.0])
    assert day[:3] @ up == pytest.approx(28.0) and night[:3] @ up == pytest.approx(-28.0)
    # local time runs with simulated time: 3699 s later it is about one Mars hour later
    w = ScenarioWind(sc.with_overrides({"slope.local_time_h": 20.0}), 1.0)
    w.i = 3699
    expected = slope_strength(20.0 + 3699 / MARS_HOUR_S, 28.0, 28.0, 14.0)
    assert w.block(1)[0, :3] @ up == pytest.approx(float(expected), rel=1e-12)


# --- turbulence: variance and correlation against the theory ----------------------------------
def _theory_correlation(kind: str, axis: int, tau: float, lags_s: np.ndarray) -> np.ndarray:
    """R(lag) / sigma^2 of the exact spectrum (numerical cosine transform)."""
    w = np.linspace(0.0, 400.0 / tau, 400_001)
    a = 1.339 * tau * w
    if kind == "dryden":
        spec = 2 / (1 + (tau * w) ** 2) if axis == 0 else (1 + 3 * (tau * w) ** 2) / (1 + (tau * w) ** 2) ** 2
    else:
        spec = (1 + a**2) ** (-5 / 6) if axis == 0 else (1 + 8 / 3 * a**2) / (1 + a**2) ** (11 / 6)
    r = np.array([np.trapezoid(spec * np.cos(w * lag), w) for lag in lags_s])
    return r / np.trapezoid(spec, w)


@pytest.mark.parametrize("kind", ["dryden", "von_karman"])
def test_turbulence_variance_and_correlation_match_the_spectrum(kind):
    sigma, lengths, V, dt = (1.0, 0.8, 0.5), (30.0, 30.0, 10.0), 3.0, 0.05
    f = TurbulenceFilter(kind, sigma, lengths, V, dt, seed=11)
    x = np.concatenate([f.block(200_000), f.block(200_000)])   # 20000 s, blocks continue one stream
    np.testing.assert_allclose(x.std(axis=0), sigma, rtol=0.08)
    assert np.all(np.abs(x.mean(axis=0)) < 0.15 * np.array(sigma))
    for axis in range(3):
        tau = lengths[axis] / V
        lags = np.array([0.5, 1.0, 2.0]) * tau
        u = x[:, axis] - x[:, axis].mean()
        rho = np.array([(u[:-int(round(lag / dt))] @ u[int(round(lag / dt)):]) / (u @ u) for lag in lags])
        np.testing.assert_allclose(rho, _theory_correlation(kind, axis, tau, lags), atol=0.07)
    again = TurbulenceFilter(kind, sigma, lengths, V, dt, seed=11).block(1000)
    assert np.array_equal(again, x[:1000])                     # seeded: bit for bit


def test_turbulence_starts_stationary_and_scales_with_height():
    first = np.array([TurbulenceFilter("von_karman", (2.0, 2.0, 1.0), (60.0, 60.0, 10.0), 10.0, 0.01, s).block(1)[0]
                      for s in range(400)])
    np.testing.assert_allclose(first.std(axis=0), (2.0, 2.0, 1.0), rtol=0.2)   # not zero at t = 0
    (lu, lv, lw), ratio = low_altitude_scales(10.0)
    h_ft = 10.0 / 0.3048
    assert lw == 10.0 and lu == lv == pytest.approx(h_ft / (0.177 + 0.000823 * h_ft) ** 1.2 * 0.3048)
    assert ratio == pytest.approx((0.177 + 0.000823 * h_ft) ** 0.4)
    assert low_altitude_scales(20.0)[0][0] > lu                # scale lengths grow with height


def test_scenario_turbulence_intensity_follows_the_mean_wind():
    sc = load_scenario(SCENARIO_DIR / "melas_gusty.toml").with_overrides({"steady.speed_m_s": 10.0})
    w = ScenarioWind(sc, 1e-3)
    u_15 = 10.0 * math.log(15.0 / 0.01) / math.log(10.0 / 0.01)     # the log profile at height_m = 15 m
    assert w.sigma_m_s[0] == pytest.approx(0.2 * u_15)
    doubled = ScenarioWind(sc.with_overrides({"turbulence.intensity_scale": 2.0}), 1e-3)
    assert doubled.sigma_m_s[0] == pytest.approx(2 * w.sigma_m_s[0])
    assert w.airspeed_m_s == pytest.approx(math.hypot(10.0, 3.0))


# --- files, errors, overrides ---------------------------------------------------------------
def test_every_scenario_file_loads_and_round_trips():
    assert {f.stem for f in FILES} >= {"calm", "melas_steady", "melas_gusty", "slope_winds", "dust_storm"}
    for f in FILES:
        sc = load_scenario(f)
        assert Scenario.from_dict(sc.to_dict()) == sc, f
        text = f.read_text()
        for line in text.splitlines():        # every number set in a file carries a comment
            code = line.split("#")[0]
            key = code.split("=")[0].strip()
            if "=" in code and any(c.isdigit() for c in code.split("=")[1]) and key not in ("name", "description",
                                                                                             "seed"):
                assert "#" in line, f"{f.name}: {line.strip()!r} has no comment"
    assert load_scenario("calm").calm and not load_scenario("melas_steady").calm


def _bad(tmp_path: Path, text: str) -> str:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    assert str(p) in str(exc.value)
    return str(exc.value)


def test_loading_errors_name_the_file_and_key(tmp_path):
    assert "gusts.0.length_m" in _bad(tmp_path, "[[gusts]]\namplitude_m_s = 3\nlength_m = -1\nstart_s = 0\n")
    assert "steady.speedo" in _bad(tmp_path, "[steady]\nspeedo = 3\n")
    assert "steady.profile" in _bad(tmp_path, "[steady]\nprofile = 'cubic'\n")
    assert "turbulence.kind" in _bad(tmp_path, "[turbulence]\nkind = 'karman'\n")
    assert "slope.upslope_m_s: missing" in _bad(tmp_path, "[slope]\ndownslope_m_s = 3\n")
    assert "steady.speed_m_s" in _bad(tmp_path, "[steady]\nspeed_m_s = nan\n")
    assert "turbulence.seed" in _bad(tmp_path, "[turbulence]\nseed = 1.5\n")
    assert "roughness_length_m" in _bad(tmp_path, "[steady]\nprofile = 'log'\nroughness_length_m = 20\n")
    assert "windy" in _bad(tmp_path, "windy = true\n")
    assert "not valid TOML" in _bad(tmp_path, "[steady\n")
    with pytest.raises(ScenarioError, match="no such scenario"):
        load_scenario(tmp_path / "missing.toml")


def test_with_overrides_and_to_dict_round_trip():
    sc = load_scenario(SCENARIO_DIR / "melas_gusty.toml")
    o = sc.with_overrides({"steady.speed_m_s": 7.5, "steady.direction_deg": 45.0, "gusts.0.amplitude_m_s": 2.0,
                           "turbulence.intensity_scale": 1.5, "turbulence.seed": 9.0,
                           "reference_airspeed_m_s": 4.0})
    assert (o.steady.speed_m_s, o.steady.direction_deg, o.gusts[0].amplitude_m_s, o.turbulence.intensity_scale,
            o.turbulence.seed, o.reference_airspeed_m_s) == (7.5, 45.0, 2.0, 1.5, 9, 4.0)
    assert o.gusts[1] == sc.gusts[1] and sc.steady.speed_m_s == 18.0     # the original is untouched
    assert Scenario.from_dict(o.to_dict()) == o
    assert load_scenario("calm").with_overrides({"steady.speed_m_s": 3.0}).steady.speed_m_s == 3.0
    for key in ("gusts.2.amplitude_m_s", "slope.local_time_h", "steady.speedy", "wind.speed", "gusts.x.start_s"):
        with pytest.raises(ValueError, match=key.replace(".", r"\.")):
            sc.with_overrides({key: 1.0})
    with pytest.raises(ValueError, match="steady.speed_m_s"):
        sc.with_overrides({"steady.speed_m_s": -1.0})            # validated as a file is
