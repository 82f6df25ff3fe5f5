"""Scenarios flown: in-process (RunConfig.scenario) and by vamex-sim (--scenario)."""
import math

import numpy as np
import pytest

from simulator import state_layout as S
from simulator.scenario import SCENARIO_DIR, Scenario, load_scenario
from simulator.wind import WindConfig
from simulator.wind_field import ScenarioWind
from simulator.wind_profile import profile_factor
from sitl.closed_loop import ROOT, RunConfig, run, run_sensed
from tests.test_sim_process import answer_with, fly, reference_frac

HOVER = ROOT / "missions" / "hover_15m.plan"
# a 1-cosine gust towards the east while the vehicle hovers at 15 m: 4 m/s, d_m = 15 m at the
# default reference airspeed hypot(0, 3) = 3 m/s, so 5 s up and 5 s down from t = 25 s
GUST = Scenario.from_dict({"name": "east gust", "gusts": [
    {"amplitude_m_s": 4.0, "length_m": 15.0, "start_s": 25.0, "direction_deg": 90.0}]})


def hover(scenario=None, **kw):
    return run(RunConfig(mission=HOVER, t_end_s=40.0, log_rate_hz=20.0, scenario=scenario, **kw))


@pytest.fixture(scope="module")
def calm():
    return hover()


def test_a_gust_blows_the_vehicle_and_balloon_downwind(calm):
    gust = hover(GUST)
    t = gust["t"]
    before = t < 25.0
    assert np.array_equal(gust["r"][before], calm["r"][before])          # nothing before the gust starts
    during = (t > 27.0) & (t < 36.0)
    east = gust["r"][during, 1] - calm["r"][during, 1]
    north = gust["r"][during, 0] - calm["r"][during, 0]
    assert east.max() > 0.05 and east.min() > -0.01                      # pushed east, downwind
    assert np.abs(north).max() < 0.3 * east.max()
    balloon_east = gust["r_balloon"][during, 1] - calm["r_balloon"][during, 1]
    assert balloon_east.max() > east.max()                               # the balloon more (its drag area)


def test_a_scenario_file_by_name_and_the_calm_scenario_fly_as_no_wind(calm):
    again = hover(SCENARIO_DIR / "calm.toml")
    np.testing.assert_array_equal(again["r"], calm["r"])
    with pytest.raises(ValueError, match="either wind or scenario"):
        hover(GUST, wind=WindConfig(steady_ned_m_s=(1.0, 0.0, 0.0)))


def test_the_balloon_feels_the_stronger_wind_aloft(calm):
    """A steady westward wind with a log profile (4 m/s at 10 m), against a uniform wind of the
    profile's speed at the vehicle's 15 m: the vehicle feels the same wind in both, the balloon
    (~5 m higher) more under the profile, and hangs further downwind."""
    u_15 = 4.0 * math.log(15.0 / 0.01) / math.log(10.0 / 0.01)
    uniform = hover(Scenario.from_dict({"steady": {"speed_m_s": u_15, "direction_deg": 270.0}}))
    log = hover(Scenario.from_dict({"steady": {"speed_m_s": 4.0, "direction_deg": 270.0, "profile": "log"}}))
    end = slice(-20, None)
    offset = lambda lg: (lg["r_balloon"] - lg["r"])[end, 1].mean()     # noqa: E731  east of the vehicle
    assert -15.0 < offset(uniform) < -1.0                                 # the balloon hangs downwind (west)
    assert offset(log) < offset(uniform) - 0.05


def test_vamex_sim_flies_a_scenario_file_and_refuses_a_bad_one(tmp_path):
    sc_path = SCENARIO_DIR / "melas_gusty.toml"
    r = fly(tmp_path, answer_with(reference_frac), "--scenario", str(sc_path), end_time=0.6, transport="udp")
    assert r.rc == 0, r.stderr
    w = r.truth["wind"]                                   # (K, n_sub, 6): vehicle's, balloon's wind
    assert w.shape == (150, 4, 6)
    # the wind of each exchange's first physics step, recomputed from the file at the logged state
    field = ScenarioWind(load_scenario(sc_path), 1e-3)
    rows = field.block(150 * 4).reshape(150, 4, 6)[:, 0]
    x = r.truth["x"]
    for k in (0, 75, 149):
        fr = profile_factor(-x[k, S.R + 2], field.prof)
        fq = profile_factor(-x[k, S.RB + 2], field.prof)
        np.testing.assert_allclose(w[k, 0, :3], fr * rows[k, :3] + rows[k, 3:], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(w[k, 0, 3:], fq * rows[k, :3] + rows[k, 3:], rtol=1e-12, atol=1e-12)
    assert np.ptp(w[:, :, 3]) > 0                         # turbulence varies
    bad = tmp_path / "bad.toml"
    bad.write_text("[[gusts]]\namplitude_m_s = 3\nlength_m = 0\nstart_s = 1\n")
    r = fly(tmp_path, answer_with(reference_frac), "--scenario", str(bad), end_time=0.2, transport="udp",
            timeout_s=20.0)
    assert r.rc == 2 and "gusts.0.length_m" in r.stderr and str(bad) in r.stderr
    r = fly(tmp_path, answer_with(reference_frac), "--scenario", str(sc_path), "--wind", "1,0,0", end_time=0.2,
            transport="udp", timeout_s=20.0)
    assert r.rc == 2 and "--scenario replaces --wind" in r.stderr


def test_dust_degrades_the_altimeter_and_the_flow_camera():
    """A [dust] section reaches the sensor models (SensorSuite overrides): more altimeter
    dropouts, fewer camera features at height; no wind, so the truth flights are the same."""
    from protocol import sensor_frame as F
    from simulator.sensors.suite import SensorSuite, SensorSuiteError
    dusty = Scenario.from_dict({"name": "dust only", "dust": {
        "altimeter_dropout_probability": 0.3, "flow_full_quality_height_m": 2.0}})
    frames = {}
    for name, sc in (("clear", None), ("dusty", dusty)):
        fl = np.zeros((2500, F.N_FRAME))                   # 10 s of 250 Hz frames
        log = run_sensed(RunConfig(mission=HOVER, t_end_s=6.0, control_rate_hz=250.0, sensors=True,
                                   scenario=sc, log_rate_hz=10.0), frame_log=fl)
        frames[name] = (fl, log)
    (clear, lc), (dust, ld) = frames["clear"], frames["dusty"]
    np.testing.assert_array_equal(lc["r"], ld["r"])          # the truth flights agree
    alt_clear = clear[:, F.F_ALT_VALID].sum()
    alt_dust = dust[:, F.F_ALT_VALID].sum()
    assert alt_dust < 0.85 * alt_clear                        # ~30 % of the samples dropped
    q = lambda fl: fl[fl[:, F.F_FLOW_VALID] == 1, F.F_FLOW_QUALITY].mean()   # noqa: E731
    assert q(dust) < q(clear)
    with pytest.raises(SensorSuiteError, match="unknown parameters"):
        SensorSuite(np.zeros(1), overrides={"altimeter": {"range_max": 3.0}})
