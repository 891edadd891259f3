"""Comfort metric: exact on motions with known derivatives, equal to savgol_filter, strict bounds."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import savgol_filter

from solvers.comfort import (ComfortBounds, comfort_metrics, comfort_series, comfort_violations,
                             within_comfort)

DT = 0.1
T = np.arange(41) * DT


def test_constant_acceleration_is_exact_up_to_the_ends():
    xy = np.column_stack([10.0 * T - 1.5 * T**2, np.zeros_like(T)])
    m = comfort_metrics(xy, np.zeros_like(T), DT)
    assert m["lon_accel_min_mps2"] == pytest.approx(-3.0, abs=1e-9)
    assert m["lon_accel_max_mps2"] == pytest.approx(-3.0, abs=1e-9)
    for name in ("lat_accel_mps2", "jerk_mps3", "lon_jerk_mps3", "yaw_rate_radps", "yaw_accel_radps2"):
        assert m[name] == pytest.approx(0.0, abs=1e-8)


def test_circle_gives_its_lateral_acceleration_and_yaw_rate():
    speed, yaw_rate = 8.0, 0.4
    radius = speed / yaw_rate
    heading = yaw_rate * T
    xy = np.column_stack([radius * np.sin(heading), radius * (1.0 - np.cos(heading))])
    s = comfort_series(xy, heading, DT)
    np.testing.assert_allclose(s["yaw_rate_radps"], yaw_rate, atol=1e-9)
    np.testing.assert_allclose(s["yaw_accel_radps2"], 0.0, atol=1e-8)
    np.testing.assert_allclose(s["lat_accel_mps2"][3:-3], speed * yaw_rate, rtol=2e-3)


def test_series_equal_direct_savgol_filter_calls():
    rng = np.random.default_rng(3)
    xy = np.cumsum(rng.normal(size=(41, 2)), axis=0)
    heading = np.cumsum(rng.normal(scale=0.1, size=41))
    s = comfort_series(xy, heading, DT)
    acc = np.gradient(np.gradient(xy, DT, axis=0, edge_order=2), DT, axis=0, edge_order=2)
    lon = np.cos(heading) * acc[:, 0] + np.sin(heading) * acc[:, 1]
    lat = -np.sin(heading) * acc[:, 0] + np.cos(heading) * acc[:, 1]
    lon_f = savgol_filter(lon, 8, 2)
    np.testing.assert_allclose(s["lon_accel_mps2"], lon_f, atol=1e-9)
    np.testing.assert_allclose(s["lat_accel_mps2"], savgol_filter(lat, 8, 2), atol=1e-9)
    np.testing.assert_allclose(s["lon_jerk_mps3"], savgol_filter(lon_f, 15, 2, deriv=1, delta=DT), atol=1e-7)
    mag = savgol_filter(np.hypot(lon, lat), 8, 2)
    np.testing.assert_allclose(s["jerk_mps3"], savgol_filter(mag, 15, 2, deriv=1, delta=DT), atol=1e-7)
    np.testing.assert_allclose(s["yaw_rate_radps"], savgol_filter(heading, 5, 2, deriv=1, delta=DT), atol=1e-9)
    np.testing.assert_allclose(s["yaw_accel_radps2"], savgol_filter(heading, 5, 3, deriv=2, delta=DT), atol=1e-7)


def test_bounds_are_strict_and_named():
    b = ComfortBounds()
    ok = {"lon_accel_min_mps2": -1.0, "lon_accel_max_mps2": 1.0, "lat_accel_mps2": 1.0, "jerk_mps3": 1.0,
          "lon_jerk_mps3": 1.0, "yaw_rate_radps": 0.1, "yaw_accel_radps2": 0.1}
    assert within_comfort(ok, b)
    on_bound = dict(ok, lon_accel_max_mps2=b.lon_accel_max_mps2, yaw_rate_radps=b.yaw_rate_radps)
    assert comfort_violations(on_bound, b) == ["lon_accel_max_mps2", "yaw_rate_radps"]
    assert not within_comfort(dict(ok, lon_accel_min_mps2=-4.1), b)


def test_bounds_defaults_scaling_and_validation():
    b = ComfortBounds()
    assert (b.lon_accel_min_mps2, b.lon_accel_max_mps2, b.lat_accel_mps2) == (-4.05, 2.40, 4.89)
    assert (b.jerk_mps3, b.lon_jerk_mps3, b.yaw_rate_radps, b.yaw_accel_radps2) == (8.37, 4.13, 0.95, 1.93)
    half = b.scaled(0.5)
    assert half.lon_accel_min_mps2 == pytest.approx(-2.025) and half.yaw_accel_radps2 == pytest.approx(0.965)
    with pytest.raises(ValueError, match="lat_accel_mps2"):
        ComfortBounds(lat_accel_mps2=-1.0)
    with pytest.raises(ValueError, match="factor"):
        b.scaled(1.5)


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="heading_rad"):
        comfort_metrics(np.zeros((41, 2)), np.zeros(40), DT)
    with pytest.raises(ValueError, match="NaN"):
        comfort_metrics(np.full((41, 2), np.nan), np.zeros(41), DT)
    with pytest.raises(ValueError, match="at least"):
        comfort_metrics(np.zeros((3, 2)), np.zeros(3), DT)
