"""The vehicle's position filter: what the controller gets instead of raw fixes."""

import numpy as np
import pytest

from uav_density_controller.localiser import PositionFilter

SIGMA, DIFFUSION, DT = 0.15, 0.001, 0.05


def test_the_filter_tracks_a_moving_drone_far_better_than_the_raw_fixes():
    rng = np.random.default_rng(4)
    n, steps = 3, 2000
    truth = np.zeros((n, 2))
    command = np.array([[0.3, 0.0], [0.0, -0.2], [0.1, 0.1]])
    filt = PositionFilter(n, SIGMA, DIFFUSION)
    raw_errors, filtered_errors = [], []
    for k in range(steps):
        if k % 200 == 0:
            command = -command           # turn around now and then
        fixes = truth + rng.normal(scale=SIGMA, size=truth.shape)
        estimate = filt.update(fixes, command, DT)
        if k > 100:
            raw_errors.append(np.abs(fixes - truth).ravel())
            filtered_errors.append(np.abs(estimate - truth).ravel())
        truth = truth + command * DT + rng.normal(size=truth.shape) * np.sqrt(2 * DIFFUSION * DT)
    raw, filtered = np.concatenate(raw_errors), np.concatenate(filtered_errors)
    assert np.std(filtered) < 0.4 * np.std(raw)
    assert abs(np.mean(np.concatenate(filtered_errors))) < 0.05


def test_a_missing_fix_keeps_the_prediction_and_the_first_fix_is_taken_as_is():
    filt = PositionFilter(2, SIGMA, DIFFUSION)
    first = np.array([[1.0, 2.0], [-1.0, 0.5]])
    np.testing.assert_array_equal(filt.update(first, np.zeros((2, 2)), DT), first)
    fixes = np.array([[np.nan, np.nan], [-1.0, 0.5]])
    estimate = filt.update(fixes, np.array([[0.2, 0.0], [0.0, 0.0]]), DT)
    np.testing.assert_allclose(estimate[0], [1.0 + 0.2 * DT, 2.0])
    assert np.isfinite(estimate).all()


def test_bad_filter_parameters_are_refused():
    with pytest.raises(ValueError, match='bad filter parameters'):
        PositionFilter(0, SIGMA, DIFFUSION)
    with pytest.raises(ValueError, match='bad filter parameters'):
        PositionFilter(2, 0.0, DIFFUSION)
