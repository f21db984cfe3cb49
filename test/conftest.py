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


#: decoder -> Counter of outcomes ("decoded", "refused"), filled by test_fuzz.py
FUZZ_OUTCOMES: dict = {}


def pytest_terminal_summary(terminalreporter):
    """The fuzzing's own statistics: the share of examples each decoder decoded."""
    if FUZZ_OUTCOMES:
        terminalreporter.section("fuzzing: examples decoded per decoder")
        for name, counts in sorted(FUZZ_OUTCOMES.items()):
            total, valid = counts["decoded"] + counts["refused"], counts["valid decoded"] + counts["valid refused"]
            line = f"{name}: {counts['decoded']} of {total} decoded ({100 * counts['decoded'] / max(total, 1):.0f} %)"
            if valid:
                line += (f"; unperturbed {counts['valid decoded']} of {valid}, perturbed "
                         f"{counts['decoded'] - counts['valid decoded']} of {total - valid}")
            terminalreporter.write_line(line)
