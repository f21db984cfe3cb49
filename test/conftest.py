import pytest

from radar_lidar_calib.datasets.samples import sample_files, shared_data_dir


@pytest.fixture(scope="session")
def samples():
    """The real samples in ../shared/data; tests that use them skip when it is absent."""
    if shared_data_dir() is None:
        pytest.skip("../shared/data is not beside this checkout")
    return sample_files()


@pytest.fixture(scope="session", autouse=True)
def own_ros_domain():
    """The ROS 2 tests talk on a domain of their own, away from anything else on this machine."""
    import os

    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
    yield
