"""Vehicle sub-models: battery, GPS, navigation estimate, gimbal, wind, geodesy, clock."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.clock import ClockConfig, ClockMode, SimClock
from sim.state import SIM_EPOCH_NS
from sim.vehicle.airframe import AirframeConfig
from sim.vehicle.battery import Battery, BatteryConfig
from sim.vehicle.estimator import EstimatorConfig, NavEstimator
from sim.vehicle.geodesy import GeodeticOrigin
from sim.vehicle.gimbal import Gimbal, GimbalConfig
from sim.vehicle.gps import FIX_3D, FIX_NONE, FIX_RTK_FIXED, FIX_RTK_FLOAT, GpsConfig, GpsReceiver
from sim.vehicle.wind import WindConfig, WindModel


def test_battery_drains_sags_and_obeys_the_drain_factor() -> None:
    af = AirframeConfig()
    hover = [af.mass_kg * 9.81 / 4] * 4
    bat = Battery(BatteryConfig(), af.rotor_disk_area_m2)
    v_rest = bat.voltage_v
    assert v_rest == pytest.approx(4 * 4.20)
    bat.update(hover, 1.0)
    assert 5.0 < bat.current_a < 25.0  # a 1.6 kg quad hovers on ~10 A at 4S
    assert bat.voltage_v < v_rest - 0.1  # sag under load
    for _ in range(600):  # 10 minutes of hover
        bat.update(hover, 1.0)
    used = bat.consumed_mah
    assert used == pytest.approx(bat.current_a * 601 / 3.6, rel=0.05)
    assert bat.remaining_pct == pytest.approx(100 * (1 - used / 5000), abs=0.01)
    fast = Battery(BatteryConfig(drain_factor=10.0), af.rotor_disk_area_m2)
    fast.update(hover, 60.0)
    slow = Battery(BatteryConfig(), af.rotor_disk_area_m2)
    slow.update(hover, 60.0)
    assert fast.consumed_mah == pytest.approx(10 * slow.consumed_mah)
    assert fast.current_a == pytest.approx(slow.current_a)  # faster drain, not more current
    empty = Battery(BatteryConfig(initial_soc=0.05), af.rotor_disk_area_m2)
    assert empty.open_circuit_voltage_v == pytest.approx(4 * 3.50)


def _run_gps(gps: GpsReceiver, seconds: float, p: np.ndarray | None = None, t0: float = 0.0) -> list:
    p = np.zeros(3) if p is None else p
    fixes = []
    t = t0
    while t < t0 + seconds:
        t += 0.02
        f = gps.update(t, p, np.zeros(3))
        if f is not None:
            fixes.append(f)
    return fixes


def test_gps_fix_noise_and_loss() -> None:
    cfg = GpsConfig()
    fixes = _run_gps(GpsReceiver(cfg, np.random.default_rng(0)), 2000.0)
    assert all(f.fix_type == FIX_NONE for f in fixes if f.t_s < cfg.time_to_first_fix_s)
    good = [f for f in fixes if f.t_s >= cfg.time_to_first_fix_s]
    assert all(f.fix_type == FIX_3D and f.satellites == cfg.satellites_open_sky for f in good)
    assert len(fixes) == pytest.approx(2000 * cfg.rate_hz, rel=0.01)
    err = np.array([f.p_world for f in good])
    assert np.std(err[:, 0]) == pytest.approx(cfg.horizontal_sigma_m, rel=0.35)
    assert np.std(err[:, 2]) == pytest.approx(cfg.vertical_sigma_m, rel=0.35)
    lost = GpsReceiver(cfg, np.random.default_rng(0))
    lost.lost = True
    assert all(f.fix_type == FIX_NONE and f.satellites == 0 for f in _run_gps(lost, 10.0))


def test_gps_follows_sky_visibility() -> None:
    def under_deck(p: np.ndarray) -> float:
        return 0.1 if p[0] > 5 else 1.0

    gps = GpsReceiver(GpsConfig(), np.random.default_rng(1), sky_visibility=under_deck)
    assert _run_gps(gps, 5.0)[-1].fix_type == FIX_3D
    f = _run_gps(gps, 1.0, p=np.array([10.0, 0.0, 3.0]), t0=5.0)[-1]
    assert f.fix_type == FIX_NONE and f.satellites < 4
    nan_sky = GpsReceiver(GpsConfig(), np.random.default_rng(1), sky_visibility=lambda p: float("nan"))
    assert _run_gps(nan_sky, 5.0)[-1].fix_type == FIX_NONE  # a broken sky model means no fix, not a crash


def test_an_rtk_receiver_reports_fixed_in_the_open_and_float_under_partial_sky() -> None:
    def half_sky(p: np.ndarray) -> float:
        return 0.45 if p[0] > 5 else 1.0  # 7 of 16 satellites: a 3D fix, too few for RTK fixed

    cfg = GpsConfig(rtk=True)
    gps = GpsReceiver(cfg, np.random.default_rng(3), sky_visibility=half_sky)
    assert _run_gps(gps, 5.0)[-1].fix_type == FIX_RTK_FIXED
    f = _run_gps(gps, 1.0, p=np.array([10.0, 0.0, 3.0]), t0=5.0)[-1]
    assert f.fix_type == FIX_RTK_FLOAT and cfg.min_satellites_3d <= f.satellites < cfg.rtk_min_satellites
    assert _run_gps(GpsReceiver(GpsConfig(), np.random.default_rng(3)), 5.0)[-1].fix_type == FIX_3D


def test_estimator_follows_gps_and_drifts_without_it() -> None:
    est = NavEstimator(EstimatorConfig(), np.random.default_rng(2))
    gps_error = np.array([0.3, -0.2, 0.5])
    t = 0.0
    for _ in range(1000):  # 20 s with GPS
        t += 0.02
        est.on_gps(t, gps_error)
        est.update(t, 0.02)
    np.testing.assert_allclose(est.error_p[:2], gps_error[:2], atol=1e-3)
    assert abs(est.error_p[2]) < 1.5  # altitude from the barometer, not GPS
    assert est.gps_fused(t)
    drift = []
    for _ in range(30):  # 30 independent 60 s GPS-denied legs
        e = NavEstimator(EstimatorConfig(), np.random.default_rng(len(drift)))
        e.on_gps(0.0, np.zeros(3))
        for k in range(3000):
            e.update(1.02 + k * 0.02, 0.02)
        assert not e.gps_fused(61.0)
        drift.append(np.hypot(*e.error_p[:2]))
    # velocity random walk sigma q: position drift ~ q t^1.5 / sqrt(3) per axis
    q = EstimatorConfig().dead_reckoning_drift_xy_m_s_per_sqrt_s
    assert 0.3 < np.sqrt(np.mean(np.square(drift))) / (q * 60**1.5 / math.sqrt(3) * math.sqrt(2)) < 2.0


def test_gimbal_slews_smoothly_within_limits_and_reaches_straight_up() -> None:
    cfg = GimbalConfig()
    g = Gimbal(cfg)
    g.set_target(pitch_rad=math.radians(90), yaw_rel_rad=math.radians(-45))
    dt, rates, angles = 0.005, [], []
    for _ in range(1000):
        g.step(dt)
        s = g.state()
        rates.append((s.pitch_rate_rad_s, s.yaw_rate_rad_s))
        angles.append((s.pitch_rad, s.yaw_rad))
    rates, angles = np.array(rates), np.array(angles)
    assert angles[-1] == pytest.approx([math.pi / 2, -math.pi / 4], abs=1e-3)
    assert np.abs(rates).max() <= math.radians(cfg.max_rate_deg_s) + 1e-9
    accel = np.abs(np.diff(rates, axis=0)) / dt
    assert accel.max() <= math.radians(cfg.max_accel_deg_s2) * (1 + 1e-6)
    g.set_target(pitch_rad=math.radians(120))  # beyond the mechanical range: clamped
    for _ in range(1000):
        g.step(dt)
    assert g.state().pitch_rad == pytest.approx(math.radians(cfg.pitch_max_deg))
    with pytest.raises(ValueError):
        GimbalConfig(initial_pitch_deg=100)


def test_wind_mean_turbulence_and_seed_isolation() -> None:
    calm = WindModel(WindConfig(), seed=0)
    assert np.all(calm.update(1.0) == 0)
    from_north = WindModel(WindConfig(speed_m_s=5.0, from_deg=0.0), seed=0)
    np.testing.assert_allclose(from_north.update(0.0), [0.0, -5.0, 0.0], atol=1e-12)  # blows southwards
    np.random.seed(123)
    before = np.random.random()
    np.random.seed(123)
    cfg = WindConfig(speed_m_s=6.0, from_deg=90.0, turbulence_m_s=1.5)
    a, b = WindModel(cfg, seed=7), WindModel(cfg, seed=7)
    ta = np.array([a.update(k * 0.05) for k in range(40000)])  # 2000 s
    tb = np.array([b.update(k * 0.05) for k in range(40000)])
    assert np.random.random() == before  # the global numpy state is left alone
    np.testing.assert_array_equal(ta, tb)  # repeatable with a seed
    assert not np.array_equal(ta, np.array([WindModel(cfg, seed=8).update(k * 0.05) for k in range(40000)]))
    assert ta[:, 0].mean() == pytest.approx(-6.0, abs=0.5)  # from the east: blows westwards
    assert ta[:, 1].std() == pytest.approx(1.5, rel=0.25)
    assert ta[:, 2].std() == pytest.approx(0.75, rel=0.25)


def test_geodesy_round_trip() -> None:
    o = GeodeticOrigin(lat_deg=47.0, lon_deg=8.5, alt_m=400.0)
    p = np.array([120.0, -35.0, 12.5])
    lat, lon, alt = o.to_geodetic(p)
    assert lat < 47.0 and lon > 8.5 and alt == pytest.approx(412.5, abs=0.01)
    np.testing.assert_allclose(o.to_world(lat, lon, alt), p, atol=1e-6)


def test_clock_modes() -> None:
    lock = SimClock(ClockConfig(mode=ClockMode.LOCKSTEP))
    assert lock.now_ns == SIM_EPOCH_NS
    for _ in range(200):
        lock.advance()
    assert lock.now_ns == SIM_EPOCH_NS + 1_000_000_000
    assert isinstance(lock.now_ns, int)
    wall = SimClock(ClockConfig(mode=ClockMode.WALL, speedup=50.0))
    assert abs(wall.now_ns - __import__("time").time_ns()) < 5e9
    for _ in range(2000):  # 10 s at 50x: ~0.2 s of pacing
        wall.advance()
        wall.pace()
    assert 10.0 < wall.real_time_factor < 80.0
    with pytest.raises(ValueError):
        ClockConfig(physics_rate_hz=150)
