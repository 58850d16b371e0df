"""Object-centric bundle adjustment from numpy arrays (badet.oba.solve_oba)."""

import numpy as np
import pytest

from badet.oba import solve_oba

FX, FY, CX, CY = 721.5, 721.5, 609.6, 172.9


def rot_y(yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def project(p):
    return np.array([FX * p[0] / p[2] + CX, FY * p[1] / p[2] + CY])


def tracklet(T=15, m=30, noise=0.0, seed=0, facing_only=False):
    """A car moving away at constant velocity, keypoints on its box, each seen in every frame
    (with facing_only, only those on the faces turned to the camera in frame 0)."""
    rng = np.random.default_rng(seed)
    size = np.array([4.2, 1.7, 1.5])  # l, w, h
    half = np.array([size[0], size[2], size[1]]) / 2  # object x, y, z
    kp = rng.uniform(-1, 1, (m, 3)) * half
    face = rng.integers(0, 3, m)
    kp[np.arange(m), face] = np.sign(rng.uniform(-1, 1, m)) * half[face]
    def centre(t):
        return np.array([2.0, 0.8, 15.0 + 0.8 * t])

    def heading(t):
        return 0.3 + 0.01 * t

    if facing_only:
        normal = np.where(np.isclose(np.abs(kp), half), np.sign(kp), 0.0)
        R0 = rot_y(heading(0))
        kp = kp[np.einsum("ij,ij->i", normal @ R0.T, kp @ R0.T + centre(0)) < 0]
        m = len(kp)
    truth = np.zeros((T, 7))
    frame, keypoint, px = [], [], []
    for t in range(T):
        c = centre(t)
        yaw = heading(t)
        truth[t] = [*c, *size, yaw]
        for i in range(m):
            frame.append(t)
            keypoint.append(i)
            px.append(project(rot_y(yaw) @ kp[i] + c))
    px = np.array(px) + noise * rng.standard_normal((len(px), 2))
    return truth, np.array(frame), np.array(keypoint), px


def test_noise_free_tracklet_is_a_fixed_point():
    truth, frame, keypoint, px = tracklet()
    sigma = np.tile([0.2, 0.2, 0.8, 0.1, 0.1, 0.1, 0.1], (len(truth), 1))
    out = solve_oba(truth, frame, keypoint, px, [FX, FY, CX, CY], sigma=sigma, function_tolerance=1e-14,
                    keypoint_prior=False)
    assert out["refined"] and out["status"] == "refined"
    assert out["boxes"].shape == (len(truth), 7)
    np.testing.assert_allclose(out["boxes"], truth, atol=1e-6)
    assert out["summary"]["final_cost"] < 1e-10
    assert out["boxes_world"] is None


def test_keypoint_prior_centre():
    """Seen from one side, the prior about the box centre pulls the solution off a noise-free
    tracklet; centred on the keypoints' ray-cast starts (their true positions here) it does not."""
    truth, frame, keypoint, px = tracklet(facing_only=True)
    sigma = np.tile([0.2, 0.2, 0.8, 0.1, 0.1, 0.1, 0.1], (len(truth), 1))
    errors = {}
    for centre in ("start", "box_centre"):
        out = solve_oba(truth, frame, keypoint, px, [FX, FY, CX, CY], sigma=sigma, function_tolerance=1e-14,
                        keypoint_prior_centre=centre)
        assert out["refined"]
        errors[centre] = np.abs(out["boxes"][:, :3] - truth[:, :3]).max()
    assert errors["start"] < 1e-6, errors
    assert errors["box_centre"] > 1e-2, errors


def test_noisy_depth_is_corrected():
    truth, frame, keypoint, px = tracklet(noise=0.5, seed=1)
    rng = np.random.default_rng(2)
    det = truth.copy()
    det[:, 2] += rng.normal(0.0, 1.0, len(det))  # monocular depth error
    sigma = np.tile([0.2, 0.2, 1.0, 0.1, 0.1, 0.1, 0.1], (len(truth), 1))
    out = solve_oba(det, frame, keypoint, px, [FX, FY, CX, CY], sigma=sigma, compute_covariance=True)
    err_det = np.abs(det[:, 2] - truth[:, 2]).mean()
    err_oba = np.abs(out["boxes"][:, 2] - truth[:, 2]).mean()
    assert err_oba < 0.6 * err_det
    cov = out["pose_covariance"]
    assert cov.shape == (len(truth), 4, 4)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    assert out["summary"]["iterations"] >= 1


def test_world_boxes_and_pass_through():
    truth, frame, keypoint, px = tracklet(T=15)
    poses = np.tile(np.eye(4), (15, 1, 1))
    poses[:, 2, 3] = np.arange(15) * 0.5
    out = solve_oba(truth, frame, keypoint, px, [FX, FY, CX, CY], T_world_cam=poses)
    assert out["boxes_world"].shape == (15, 7)
    np.testing.assert_allclose(out["boxes_world"][:, 2] - out["boxes"][:, 2], poses[:, 2, 3], atol=1e-9)
    short = solve_oba(truth[:5], frame[frame < 5], keypoint[frame < 5], px[frame < 5], [FX, FY, CX, CY])
    assert not short["refined"] and short["status"] == "too_few_frames"
    np.testing.assert_array_equal(short["boxes"], truth[:5])


def test_schur_pcg_reaches_the_dense_minimum():
    truth, frame, keypoint, px = tracklet(T=40, m=20, noise=0.5, seed=3)
    rng = np.random.default_rng(4)
    det = truth + rng.normal(0.0, [0.1, 0.05, 0.5, 0.1, 0.05, 0.05, 0.05], truth.shape)
    cam = [FX, FY, CX, CY]
    kw = dict(function_tolerance=1e-13, parameter_tolerance=1e-13, loss="cauchy")
    dense = solve_oba(det, frame, keypoint, px, cam, **kw)
    pcg = solve_oba(det, frame, keypoint, px, cam, linear_solver="schur_pcg", iterative_min_size=0,
                    elimination="keypoints", linear_model_tolerance=1e-6, **kw)
    assert dense["refined"] and pcg["refined"]
    assert dense["summary"]["linear_iterations"] == 0 and pcg["summary"]["linear_iterations"] > 0
    # Steps whose band preconditioner was indefinite (block Jacobi instead): none for the dense solver.
    assert dense["summary"]["preconditioner_fallbacks"] == 0
    assert 0 <= pcg["summary"]["preconditioner_fallbacks"] <= pcg["summary"]["iterations"]
    np.testing.assert_allclose(pcg["summary"]["final_cost"], dense["summary"]["final_cost"], rtol=1e-8)
    np.testing.assert_allclose(pcg["boxes"], dense["boxes"], atol=1e-5)


def test_eliminating_the_poses_first_takes_the_same_steps():
    # Few keypoints over many frames: "automatic" eliminates the poses' band first.
    truth, frame, keypoint, px = tracklet(T=40, m=6, noise=0.5, seed=5)
    rng = np.random.default_rng(6)
    det = truth + rng.normal(0.0, [0.1, 0.05, 0.5, 0.1, 0.05, 0.05, 0.05], truth.shape)
    cam = [FX, FY, CX, CY]
    kw = dict(function_tolerance=1e-12, parameter_tolerance=1e-12)
    out = {e: solve_oba(det, frame, keypoint, px, cam, elimination=e, **kw) for e in ("keypoints", "poses", "automatic")}
    assert all(o["refined"] for o in out.values())
    assert out["keypoints"]["summary"]["elimination"] == "keypoints"
    assert out["poses"]["summary"]["elimination"] == "poses"
    assert out["automatic"]["summary"]["elimination"] == "poses"
    assert out["poses"]["summary"]["iterations"] == out["keypoints"]["summary"]["iterations"]
    np.testing.assert_allclose(out["poses"]["summary"]["final_cost"], out["keypoints"]["summary"]["final_cost"],
                               rtol=1e-10)
    np.testing.assert_allclose(out["poses"]["boxes"], out["keypoints"]["boxes"], atol=1e-8)
    with pytest.raises(ValueError, match=r"elimination'\]: expected"):
        solve_oba(det, frame, keypoint, px, cam, elimination="points")


def test_bad_input_raises_value_error():
    truth, frame, keypoint, px = tracklet(T=12, m=10)
    cam = [FX, FY, CX, CY]
    with pytest.raises(ValueError, match="detections"):
        solve_oba(truth[:, :6], frame, keypoint, px, cam)
    with pytest.raises(ValueError, match="px"):
        solve_oba(truth, frame, keypoint, px[:, :1], cam)
    with pytest.raises(ValueError, match="keypoint"):
        solve_oba(truth, frame, keypoint[:-1], px, cam)
    with pytest.raises(ValueError, match="frame"):
        solve_oba(truth, frame + 100, keypoint, px, cam)
    with pytest.raises(ValueError, match="camera"):
        solve_oba(truth, frame, keypoint, px, cam[:3])
    with pytest.raises(ValueError, match="sigma"):
        solve_oba(truth, frame, keypoint, px, cam, sigma=np.ones((3, 7)))
    with pytest.raises(ValueError, match="unknown name"):
        solve_oba(truth, frame, keypoint, px, cam, nonsense=1)
    with pytest.raises(ValueError, match="yaw_rate_sigma"):
        solve_oba(truth, frame, keypoint, px, cam, yaw_rate_sigma=-0.1)
    with pytest.raises(ValueError, match=r"pose_model'\]: expected 'yaw_only' or 'se3'"):
        solve_oba(truth, frame, keypoint, px, cam, pose_model="affine")
    with pytest.raises(ValueError, match=r"keypoint_init'\]: expected 'origin' or 'ray_cast'"):
        solve_oba(truth, frame, keypoint, px, cam, keypoint_init="surface")
    with pytest.raises(ValueError, match="keypoint_init.*wrong type"):
        solve_oba(truth, frame, keypoint, px, cam, keypoint_init=3)
    with pytest.raises(ValueError, match=r"linear_solver'\]: expected 'schur_dense' or 'schur_pcg'"):
        solve_oba(truth, frame, keypoint, px, cam, linear_solver="cholmod")
    with pytest.raises(ValueError, match="linear_solver must be schur_dense or schur_pcg"):
        solve_oba(truth, frame, keypoint, px, cam, linear_solver="dense_qr")
    with pytest.raises(ValueError, match="linear_model_tolerance"):
        solve_oba(truth, frame, keypoint, px, cam, linear_model_tolerance=1.0)
    with pytest.raises(ValueError, match="keypoint_prior_centre"):
        solve_oba(truth, frame, keypoint, px, cam, keypoint_prior_centre="centroid")
    bad = truth.copy()
    bad[3, 3] = -1.0
    with pytest.raises(ValueError, match="l must be positive"):
        solve_oba(bad, frame, keypoint, px, cam)
    bad = px.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="px.x"):
        solve_oba(truth, frame, keypoint, bad, cam)
