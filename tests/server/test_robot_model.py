"""An independent check of the limb model: PyBullet's forward kinematics of the URDF built from
the settings agrees with ours."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pybullet
import pytest

from protocol.kinematics import forward
from protocol.settings import Settings
from server.robot_model import limb_urdf


@pytest.fixture
def bullet() -> Iterator[int]:
    client = pybullet.connect(pybullet.DIRECT)
    yield client
    pybullet.disconnect(client)


@pytest.mark.parametrize("which", ["virtual_settings", "poppy_settings"])
def test_pybullet_link_frames_match_forward_kinematics(
    which: str, request: pytest.FixtureRequest, bullet: int, tmp_path: Path
) -> None:
    settings: Settings = request.getfixturevalue(which)
    limb = settings.limb_model()
    urdf = tmp_path / "limb.urdf"
    urdf.write_text(limb_urdf(limb))
    body = pybullet.loadURDF(str(urdf), useFixedBase=True, physicsClientId=bullet)
    names = [pybullet.getJointInfo(body, i, physicsClientId=bullet)[1].decode()
             for i in range(pybullet.getNumJoints(body, physicsClientId=bullet))]
    assert names == ["shoulder", "elbow", "wrist", "tip_joint"]

    rng = np.random.default_rng(42)
    lim = limb.limits_array()
    for _ in range(50):
        q = rng.uniform(lim[:, 0], lim[:, 1])
        for i in range(3):
            pybullet.resetJointState(body, i, float(q[i]), physicsClientId=bullet)
        frames = [pybullet.getLinkState(body, i, computeForwardKinematics=True,
                                        physicsClientId=bullet)[4] for i in range(4)]
        world = np.array(frames)
        assert np.abs(world[:, 1]).max() < 1e-9  # everything stays in the plane P (y = 0)
        ours = forward(limb, q).points()  # shoulder, elbow, hand, tip
        theirs = world[:, [0, 2]]  # plane P is PyBullet's x–z plane
        np.testing.assert_allclose(theirs, ours, atol=1e-6)


def test_tip_zone_is_a_collision_cylinder_over_the_foils_end(
        virtual_settings: Settings, bullet: int, tmp_path: Path) -> None:
    limb = virtual_settings.limb_model()
    for zone, expected in ((None, 0), (0.05, 1)):
        urdf = tmp_path / f"limb-{zone}.urdf"
        urdf.write_text(limb_urdf(limb, tip_zone=zone))
        body = pybullet.loadURDF(str(urdf), useFixedBase=True, physicsClientId=bullet,
                                 flags=pybullet.URDF_USE_IMPLICIT_CYLINDER)
        shapes = pybullet.getCollisionShapeData(body, 3, physicsClientId=bullet)
        assert len(shapes) == expected
        if zone is not None:
            _, _, kind, dims, _, offset, _ = shapes[0]
            assert kind == pybullet.GEOM_CYLINDER
            assert dims[:2] == pytest.approx((zone * limb.foil, 0.005))  # length, radius
            assert offset[0] == pytest.approx(-zone * limb.foil / 2)  # ends at the tip
    with pytest.raises(ValueError, match="tip_zone"):
        limb_urdf(limb, tip_zone=1.5)
