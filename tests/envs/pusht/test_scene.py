"""PushT's plot scene (envs/pusht/scene.py)."""

from __future__ import annotations

import numpy as np

from vqbet_cli.envs.pusht.env import block_keypoints
from vqbet_cli.envs.pusht.scene import pusht_pose_from_keypoints


def test_pose_from_keypoints_inverts_the_env() -> None:
    for pose in [(100.0, 200.0, 0.3), (300.0, 400.0, -2.5), (256.0, 256.0, 3.0)]:
        np.testing.assert_allclose(
            pusht_pose_from_keypoints(block_keypoints(pose)), pose, atol=1e-6
        )
