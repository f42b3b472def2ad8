"""geometry.rotations against scipy's Rotation on random rotations, and its two quaternion orders."""

import numpy as np
from scipy.spatial.transform import Rotation

from geometry.rotations import matrix_from_quat_xyzw, quat_wxyz, quat_xyzw, rot_axis, rot_z


def test_quaternions_match_scipy_up_to_sign_and_round_trip():
    for R in Rotation.random(300, random_state=7).as_matrix():
        q = quat_xyzw(R)
        ref = Rotation.from_matrix(R).as_quat()
        assert min(np.abs(q - ref).max(), np.abs(q + ref).max()) < 1e-9
        assert np.allclose(matrix_from_quat_xyzw(q), R, atol=1e-12)
        w = quat_wxyz(R)
        assert np.allclose(w, np.r_[q[3], q[:3]])


def test_axis_rotations():
    assert np.allclose(rot_z(np.pi / 2) @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(rot_axis([0, 0, 2.0], 0.3), rot_z(0.3))
    # near-180 degree rotations take the diagonal branches
    R = rot_axis([1, 1e-9, 0], np.pi)
    assert np.allclose(matrix_from_quat_xyzw(quat_xyzw(R)), R, atol=1e-9)
