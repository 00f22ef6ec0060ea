import pytest

from dynamics.description import load_robot


@pytest.fixture(scope="session")
def robot():
    return load_robot("iwr")


@pytest.fixture(scope="session")
def stiffness_model(robot):
    from stiffness.model import StiffnessModel
    return StiffnessModel(robot)


@pytest.fixture(scope="session")
def kin(robot):
    from dynamics.hybrid import HybridKinematics
    return HybridKinematics(robot)
