import numpy as np
import pinocchio as pin
import pytest

from robot.model import load_arm
from robot.tasks import manipulability_and_gradient


@pytest.mark.parametrize("name", ["baxter_left", "panda"])
def test_load_arm_is_seven_dof_with_limits(name):
    arm = load_arm(name)
    assert arm.nq == 7 and len(arm.joint_names) == 7
    assert np.all(arm.q_min_rad < arm.q_max_rad)
    assert np.all(arm.qdot_max_rad_s > 0)
    assert np.all((arm.q_home_rad >= arm.q_min_rad) & (arm.q_home_rad <= arm.q_max_rad))
    T = arm.ee_pose(arm.q_home_rad)
    assert T.shape == (4, 4) and np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3))
    assert arm.ee_frame_id != arm.elbow_frame_id


def test_unknown_arm():
    with pytest.raises(ValueError):
        load_arm("ur5")


@pytest.mark.parametrize("name", ["baxter_left", "panda"])
def test_manipulability_gradient_matches_finite_differences(name):
    arm = load_arm(name)
    rng = np.random.default_rng(3)
    q = arm.q_home_rad + rng.uniform(-0.3, 0.3, 7)

    def mu_of(qq):
        arm.forward(qq)
        return manipulability_and_gradient(pin.getFrameJacobian(arm.model, arm.data, arm.ee_frame_id, pin.WORLD))

    mu, grad = mu_of(q)
    h = 1e-6
    fd = np.array([(mu_of(q + h * e)[0] - mu_of(q - h * e)[0]) / (2 * h) for e in np.eye(7)])
    assert mu > 0
    np.testing.assert_allclose(grad, fd, atol=1e-7)
    # the index does not depend on the Jacobian's reference point
    arm.forward(q)
    J_lwa = pin.getFrameJacobian(arm.model, arm.data, arm.ee_frame_id, pin.LOCAL_WORLD_ALIGNED)
    assert np.sqrt(np.linalg.det(J_lwa @ J_lwa.T)) == pytest.approx(mu, rel=1e-9)
