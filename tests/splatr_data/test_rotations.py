"""Quaternion <-> matrix conversions against scipy on random and edge-case rotations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from splatr_data.errors import DataError
from splatr_data.rotations import matrix_to_quat_wxyz, quat_wxyz_to_matrix, yaw_quat_wxyz


def test_round_trip_matches_scipy_on_random_and_half_turn_rotations():
    rots = list(Rotation.random(200, random_state=3))
    # traces <= 0 take the other three branches of Shepperd's method
    rots += [Rotation.from_euler(ax, 180, degrees=True) for ax in ("x", "y", "z")]
    rots += [Rotation.from_rotvec(np.array([1.0, 1.0, 0.0]) / np.sqrt(2) * np.pi)]
    for r in rots:
        R = r.as_matrix()
        q = matrix_to_quat_wxyz(R)
        x, y, z, w = r.as_quat()
        ref = np.array([w, x, y, z]) * (1 if w >= 0 else -1)
        assert q[0] >= 0 and np.linalg.norm(q) == pytest.approx(1.0)
        if abs(q[0]) > 1e-9:  # at w = 0, q and -q are both valid
            assert q == pytest.approx(ref, abs=1e-9)
        assert quat_wxyz_to_matrix(q) == pytest.approx(R, abs=1e-9)


def test_yaw_quaternion_turns_x_into_y_and_zero_quaternion_is_refused():
    R = quat_wxyz_to_matrix(yaw_quat_wxyz(np.pi / 2))
    assert R @ np.array([1.0, 0, 0]) == pytest.approx([0, 1.0, 0], abs=1e-12)
    with pytest.raises(DataError, match="no length"):
        quat_wxyz_to_matrix(np.zeros(4))
