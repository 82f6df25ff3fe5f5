"""Steady wind and seeded Dryden turbulence (simulator/wind.py)."""
import numpy as np
import pytest

from simulator.wind import Wind, WindConfig


def test_off_by_default_and_steady_is_constant():
    w = Wind(None, 1e-3)
    assert w.constant
    np.testing.assert_array_equal(w.sample(), np.zeros(3))
    w = Wind(WindConfig(steady_ned_m_s=(2.0, -1.0, 0.0)), 1e-3)
    np.testing.assert_array_equal(w.sample(), [2.0, -1.0, 0.0])


def test_turbulence_statistics_and_seed():
    cfg = WindConfig(turbulence=True, sigma_m_s=(0.5, 0.4, 0.2), length_m=(30.0, 30.0, 6.0),
                     reference_airspeed_m_s=3.0, seed=7)
    dt = 1e-2
    a = Wind(cfg, dt)
    samples = np.array([a.sample() for _ in range(200_000)])     # 2000 s, ~200 correlation times
    np.testing.assert_allclose(samples.std(axis=0), cfg.sigma_m_s, rtol=0.15)
    assert np.all(np.abs(samples.mean(axis=0)) < 0.2 * np.array(cfg.sigma_m_s))
    # correlated over about L/V, not white
    u = samples[:, 0] - samples[:, 0].mean()
    lag = int(round(30.0 / 3.0 / dt))
    rho_lag = (u[:-lag] @ u[lag:]) / (u @ u)
    assert np.exp(-1) * 0.6 < rho_lag < np.exp(-1) * 1.4
    b = Wind(cfg, dt)
    np.testing.assert_array_equal(np.array([b.sample() for _ in range(100)]), samples[:100])


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="sigma"):
        WindConfig(turbulence=True, sigma_m_s=(-1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="steady_ned_m_s"):
        WindConfig(steady_ned_m_s=(float("nan"), 0.0, 0.0))
