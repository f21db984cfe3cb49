"""flake8 as `ros2 pkg create --build-type ament_python` sets it up, with this package's settings
(setup.cfg's [flake8]: ament's rules, the line length and quotes this code uses)."""
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
CHECKED = ["radar_lidar_calib", "test", "bench", "launch", "setup.py"]


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    from ament_flake8.main import main_with_errors

    rc, errors = main_with_errors(argv=["--config", str(ROOT / "setup.cfg"), *(str(ROOT / p) for p in CHECKED)])
    assert rc == 0, f"Found {len(errors)} code style errors / warnings:\n" + "\n".join(errors)
