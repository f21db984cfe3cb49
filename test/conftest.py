import pytest

from radar_lidar_calib.datasets.samples import sample_files, shared_data_dir


@pytest.fixture(scope="session")
def samples():
    """The real samples in ../shared/data; tests that use them skip when it is absent."""
    if shared_data_dir() is None:
        pytest.skip("../shared/data is not beside this checkout")
    return sample_files()
