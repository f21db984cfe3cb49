"""pep257 as `ros2 pkg create --build-type ament_python` sets it up: ament's convention, and this
code's docstrings, whose first sentence may wrap over lines and start with a name in code."""
import pytest

from test_flake8 import CHECKED, ROOT

#: on top of ament's: a summary over several lines (D205, D209, D213, D400, D415), not in the
#: imperative (D401), starting with a name in code (D402, D403)
HOUSE_STYLE = ["D205", "D209", "D213", "D400", "D401", "D402", "D403", "D415"]


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    from ament_pep257.main import main

    assert main(argv=["--add-ignore", *HOUSE_STYLE, "--", *(str(ROOT / p) for p in CHECKED)]) == 0, \
        "Found code style errors / warnings"
