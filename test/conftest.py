from collections import Counter

import pytest

from radar_lidar_calib.datasets.samples import sample_files, shared_data_dir


@pytest.fixture(scope="session")
def samples():
    """The real samples in ../shared/data; tests that use them skip when it is absent."""
    if shared_data_dir() is None:
        pytest.skip("../shared/data is not beside this checkout")
    return sample_files()


def pytest_configure(config):
    config.addinivalue_line("markers", "serial: real-time assertions (ROS 2 node processes at rate 1, "
                            "wall-clock staleness); `make test` runs them alone, after the others ran on "
                            "every core")
    for name in ("linter", "flake8", "pep257"):  # as ament's pytest plugins name them
        config.addinivalue_line("markers", f"{name}: a linter of the ROS package template")


@pytest.fixture(scope="session", autouse=True)
def own_ros_domain():
    """The ROS 2 tests talk on a domain of their own, away from anything else on this machine: one
    per pytest-xdist worker (gw0, gw1, ...) of this run."""
    import os

    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    if worker.startswith("gw"):
        n = max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
        slots = max(1, 100 // n)
        os.environ.setdefault("ROS_DOMAIN_ID", str(1 + (os.getppid() % slots) * n + int(worker[2:]) % n))
    else:
        os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
    yield


#: decoder -> Counter of outcomes ("decoded", "refused"), filled by test_fuzz.py
FUZZ_OUTCOMES: dict = {}


def pytest_sessionfinish(session):
    """A pytest-xdist worker hands its fuzzing statistics to the controller."""
    if hasattr(session.config, "workeroutput"):
        session.config.workeroutput["fuzz_outcomes"] = {k: dict(v) for k, v in FUZZ_OUTCOMES.items()}


@pytest.hookimpl(optionalhook=True)  # a pytest-xdist hook
def pytest_testnodedown(node, error):
    """The controller sums the workers' fuzzing statistics."""
    for name, counts in getattr(node, "workeroutput", {}).get("fuzz_outcomes", {}).items():
        FUZZ_OUTCOMES.setdefault(name, Counter()).update(counts)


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
