import os

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def r3():
    import pinavoid

    return pinavoid.load_robot("planar_3r")


@pytest.fixture(scope="session")
def panda():
    import pinavoid

    return pinavoid.load_robot("panda")


@pytest.fixture(scope="session")
def xarm7():
    import pinavoid

    return pinavoid.load_robot("xarm7")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
