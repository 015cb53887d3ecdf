from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _shared() -> Path:
    for cand in (ROOT.parent / "shared", ROOT / "shared", Path("/work/shared")):
        if (cand / "data" / "ros-industrial").is_dir():
            return cand
    return ROOT.parent / "shared"


SHARED = _shared()


@pytest.fixture(autouse=True)
def _collision_cache_in_tmp(
    tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Tests never write the user's collision-model cache: it lives in a session folder."""
    monkeypatch.setenv("CLOUDTRAJ_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "model-cache"))


ROS_URDF = SHARED / "data/ros-industrial/abb_irb6640_support/urdf/irb6640_185_280.urdf"


@pytest.fixture(scope="session")
def robot():
    from cloudtraj import Robot

    return Robot.irb6640()


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def ros_urdf() -> Path:
    if not ROS_URDF.is_file():
        pytest.skip("shared/data/ros-industrial is not present")
    return ROS_URDF
