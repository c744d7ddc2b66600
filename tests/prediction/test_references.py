import numpy as np

from perception.prediction.config import CODA, ETH_UCY, MOTION_MODES, WHEELCHAIR
from perception.prediction.references import reference_trajectories, reference_trajectories_loop


def test_vectorised_equals_step_loop():
    for cfg in (CODA, WHEELCHAIR, ETH_UCY):
        np.testing.assert_allclose(reference_trajectories(cfg), reference_trajectories_loop(cfg), atol=1e-5)


def test_analytic_construction():
    cfg = CODA
    refs = reference_trajectories(cfg)  # (3, 49, 24, 2)
    assert refs.shape == (3, 49, 24, 2)
    T = cfg.pred_len
    t = np.arange(1, T + 1)
    m = len(MOTION_MODES)
    for c, scale in enumerate(cfg.speed_scale):
        np.testing.assert_allclose(refs[c, 0], 0.0, atol=1e-7)  # stationary twice
        straight = refs[c, 1 * m + 1]  # slow forward twice: a straight line toward -x
        np.testing.assert_allclose(straight[:, 0], -scale * t, rtol=1e-5)
        np.testing.assert_allclose(straight[:, 1], 0.0, atol=1e-5)
        # fast forward then stationary: 2*scale per step for T/2 steps, then stays
        np.testing.assert_allclose(refs[c, 2 * m + 0, -1], [-2 * scale * T / 2, 0.0], atol=1e-5)
    # slight left twice (turn +0.25 for T steps): heading pi + pi/8 at the end; arc of T steps of length `scale`
    left = refs[0, 3 * m + 3]
    d = np.diff(np.concatenate([[[0, 0]], left]), axis=0)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), cfg.speed_scale[0], rtol=1e-5)
    heading = np.arctan2(d[-1, 1], d[-1, 0]) % (2 * np.pi)
    np.testing.assert_allclose(heading, np.pi + np.pi / 8, rtol=1e-5)
    assert left[-1, 1] < 0  # heading > pi means turning toward -y from -x: left of the direction of motion
    # left and right turns mirror each other
    np.testing.assert_allclose(refs[:, 3 * m + 3] * [1, -1], refs[:, 4 * m + 4], atol=1e-6)
