import os
import signal

import pytest

from dynamics.description import load_robot

# The compiled-function cache is off in the suite (results then never depend on what an earlier
# run compiled); tests/test_function_source.py turns it on in a temporary directory.
os.environ.setdefault("STIFFPLAN_CACHE_DIR", "off")

# The interrupt tests send SIGINT and SIGTERM to the suite's own process and to the commands it
# starts. A suite started in the background of a non-interactive shell (`make test &`, nohup, a CI
# runner's job) inherits those signals ignored, and the product rightly keeps an ignored signal
# ignored (service/entry.py), so the tests would see no interrupt. The suite therefore gives itself,
# and the commands it starts, Python's own handling of an ignored SIGINT/SIGTERM back.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
if signal.getsignal(signal.SIGTERM) == signal.SIG_IGN:
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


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
