import math

import pytest

from radar_lidar_calib.config import config_file, defaults, load_params, PARAMETERS, share_dir
from radar_lidar_calib.errors import ConfigError
from radar_lidar_calib.lidar import LidarBevStyle, SpinModel
from radar_lidar_calib.radar import PRESETS, RadarLayout


def _close(a, b):
    return a == b or (isinstance(a, float) and math.isclose(a, b, rel_tol=1e-6))


def test_default_yaml_states_every_default():
    params = load_params(config_file("default.yaml"))
    assert set(params) == set(PARAMETERS)
    assert all(_close(params[k], v) for k, v in defaults().items()), \
        {k: (params[k], v) for k, v in defaults().items() if not _close(params[k], v)}


def test_core_defaults_match_the_parameter_registry():
    assert RadarLayout() == RadarLayout.from_params(defaults()) == PRESETS["mulran"]
    assert SpinModel() == SpinModel.from_params(defaults())
    assert LidarBevStyle() == LidarBevStyle.from_params(defaults())


@pytest.mark.parametrize("name", ["oxford.yaml", "boreas.yaml", "boreas_rt.yaml", "kitti.yaml"])
def test_dataset_configs_load_and_match_presets(name):
    params = load_params(config_file(name))
    preset = name.removesuffix(".yaml")
    if preset in PRESETS:
        assert RadarLayout.from_params(params) == PRESETS[preset]
    else:  # kitti: HDL-64E points stored counter-clockwise from the front
        assert SpinModel.from_params(params) == SpinModel(0.1, "start", "ccw", 0.0)


def test_bare_mapping_and_node_sections(tmp_path):
    (tmp_path / "bare.yaml").write_text("radar:\n  layout: azimuth_rows\nbev:\n  resolution: 1\n")
    p = load_params(tmp_path / "bare.yaml")
    assert p["radar.layout"] == "azimuth_rows" and p["bev.resolution"] == 1.0
    (tmp_path / "nodes.yaml").write_text(
        "/**:\n  ros__parameters:\n    bev: {size: 200}\n"
        "radar_bev_node:\n  ros__parameters:\n    bev.size: 256\n")
    assert load_params(tmp_path / "nodes.yaml")["bev.size"] == 256


@pytest.mark.parametrize("text,match", [
    ("radar:\n  layuot: range_rows\n", r"unknown parameter 'radar.layuot' \(did you mean 'radar.layout'\?\)"),
    ("bev:\n  resolution: fine\n", r"'bev.resolution' = 'fine' is a str; expected a float"),
    ("radar:\n  stamp: later\n", r"'radar.stamp' = 'later'; expected one of"),
    ("bev:\n  size: true\n", r"'bev.size' = True is a bool"),
    ("[1, 2]\n", "must be a mapping"),
])
def test_bad_parameter_files_are_named(tmp_path, text, match):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=match) as err:
        load_params(f)
    assert str(f) in str(err.value)


def test_share_dir_has_the_installed_files():
    share = share_dir()
    assert (share / "package.xml").is_file() and (share / "config" / "default.yaml").is_file()
