"""so(3) log and geodesic interpolation (geometry.rotations)."""

from __future__ import annotations

import numpy as np

from shapo_cli.geometry.rotations import (
    axis_angle_to_matrix,
    interpolate_rotation,
    matrix_to_axis_angle,
    random_rotation,
    rotation_angle_deg,
)


def test_log_inverts_exp_up_to_a_half_turn():
    rng = np.random.default_rng(0)
    for _ in range(50):
        R = random_rotation(rng)
        np.testing.assert_allclose(axis_angle_to_matrix(matrix_to_axis_angle(R)), R, atol=1e-9)
    for v in ([0.0, 0.0, 0.0], [1e-8, 0.0, 0.0], [np.pi, 0.0, 0.0], [0.0, 0.3 * np.pi, 0.4 * np.pi]):
        R = axis_angle_to_matrix(np.array(v))
        np.testing.assert_allclose(axis_angle_to_matrix(matrix_to_axis_angle(R)), R, atol=1e-7)


def test_interpolation_walks_the_geodesic():
    rng = np.random.default_rng(1)
    R0, R1 = random_rotation(rng), random_rotation(rng)
    total = rotation_angle_deg(R0, R1)
    np.testing.assert_allclose(interpolate_rotation(R0, R1, 0.0), R0, atol=1e-9)
    np.testing.assert_allclose(interpolate_rotation(R0, R1, 1.0), R1, atol=1e-9)
    for w in (0.25, 0.5, 0.8):
        M = interpolate_rotation(R0, R1, w)
        assert abs(rotation_angle_deg(R0, M) - w * total) < 1e-6
        assert abs(rotation_angle_deg(M, R1) - (1 - w) * total) < 1e-6
