import os

import pytest

from dynamics.description import load_robot

# The compiled-function cache is off in the suite (results then never depend on what an earlier
# run compiled); tests/test_function_source.py turns it on in a temporary directory.
os.environ.setdefault("STIFFPLAN_CACHE_DIR", "off")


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
