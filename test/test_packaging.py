"""The package installs both ways: pip into a fresh venv, and colcon into a ROS-style workspace."""
import os
from pathlib import Path
import shutil
import site
import subprocess
import sys
import venv

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARE_FILES = ["share/radar_lidar_calib/package.xml", "share/radar_lidar_calib/config/default.yaml",
               "share/radar_lidar_calib/config/oxford.yaml",
               "share/ament_index/resource_index/packages/radar_lidar_calib",
               "share/radar_lidar_calib/launch/calibration.launch.py"]
#: the ROS 2 executables (a contract)
EXECUTABLES = ["radar_bev_node", "lidar_bev_node", "trajectory_node", "calibration_node", "calibration_stack",
               "bag_player"]


def _source_copy(dst: Path) -> Path:
    """The tracked sources only (no .venv, build folders or egg-info)."""
    shutil.copytree(REPO, dst, ignore=shutil.ignore_patterns(
        ".venv", ".git", "build", "install", "log", "*.egg-info", "__pycache__", "demo_out", ".pytest_cache"))
    return dst


def _run(cmd, **kw):
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600, **kw)
    assert out.returncode == 0, f"{cmd}\n{out.stdout}\n{out.stderr}"
    return out.stdout


def test_pip_install_into_a_fresh_venv(tmp_path):
    src = _source_copy(tmp_path / "src")
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
          "-w", str(tmp_path / "wheels"), str(src)])
    wheel = next((tmp_path / "wheels").glob("radar_lidar_calib-*.whl"))
    env_dir = tmp_path / "fresh"
    venv.create(env_dir, with_pip=True)
    py = env_dir / "bin" / "python"
    _run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)])
    # the dependencies come from the test venv (a fresh download of torch is not the point here)
    purelib = _run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).strip()
    Path(purelib, "zz_deps.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    exe = env_dir / "bin" / "radar-lidar-calib"
    assert exe.is_file() and os.access(exe, os.X_OK)
    for name in EXECUTABLES:  # console scripts on PATH after pip install
        assert os.access(env_dir / "bin" / name, os.X_OK), name
    assert not (env_dir / "lib" / "radar_lidar_calib").exists()  # setup.cfg's colcon dirs stay out
    for rel in SHARE_FILES:
        assert (env_dir / rel).is_file(), rel
    env = {k: v for k, v in os.environ.items() if k != "AMENT_PREFIX_PATH"}
    assert "bev" in _run([str(exe), "--help"], env=env, cwd=tmp_path)
    found = _run([str(py), "-c", "from radar_lidar_calib.config import share_dir; print(share_dir())"],
                 env=env, cwd=tmp_path).strip()
    assert Path(found) == env_dir / "share" / "radar_lidar_calib"
    model = _run([str(py), "-c", "from radar_lidar_calib.translate import default_model_path as p; "
                                 "print(p(), p().stat().st_size)"], env=env, cwd=tmp_path).split()
    assert Path(model[0]).is_relative_to(env_dir) and int(model[1]) > 100_000  # the shipped generator
    profile = _run([str(py), "-c", "from radar_lidar_calib.nodes.common import fastdds_profile as f; print(f({}))"],
                   env=env, cwd=tmp_path).strip()
    assert Path(profile).is_relative_to(env_dir) and Path(profile).is_file()  # the nodes' Fast DDS profile


@pytest.mark.parametrize("symlink", [False, True], ids=["install", "symlink-install"])
def test_colcon_build_gives_the_ros_layout(tmp_path, symlink):
    colcon = shutil.which("colcon") or str(Path(sys.executable).parent / "colcon")
    if not Path(colcon).exists():
        pytest.fail("colcon is not installed: `make venv` installs colcon-common-extensions")
    ws = tmp_path / "ws"
    _source_copy(ws / "src" / "radar_lidar_calib")
    cmd = [colcon, "build", "--base-paths", "src", "--event-handlers", "console_cohesion-"]
    _run(cmd + (["--symlink-install"] if symlink else []), cwd=ws)
    prefix = ws / "install" / "radar_lidar_calib"
    exe = prefix / "lib" / "radar_lidar_calib" / "radar-lidar-calib"  # where `ros2 run` looks
    assert exe.is_file() and os.access(exe, os.X_OK)
    for name in EXECUTABLES:
        assert os.access(prefix / "lib" / "radar_lidar_calib" / name, os.X_OK), name
    for rel in SHARE_FILES:
        assert (prefix / rel).exists(), rel
    # as a ROS user does: source the workspace, then run the executable `ros2 run` would find
    env = {k: v for k, v in os.environ.items() if k not in ("AMENT_PREFIX_PATH", "PYTHONPATH")}
    player = prefix / "lib" / "radar_lidar_calib" / "bag_player"
    script = (f"source {ws / 'install' / 'setup.bash'} && {exe} --help && {player} --help && {sys.executable} -c "
              "'import radar_lidar_calib as m; from radar_lidar_calib.config import share_dir; "
              "print(m.__file__); print(share_dir()); from radar_lidar_calib.nodes.common import fastdds_profile; "
              "print(fastdds_profile({}))'")
    out = _run(["bash", "-c", script], env=env, cwd=tmp_path).strip().splitlines()
    module, found, profile = out[-3], out[-2], out[-1]
    assert Path(profile).is_file() and Path(profile).resolve().is_relative_to(ws)  # the nodes' Fast DDS profile
    assert "radar-lidar-calib" in "\n".join(out[:-3]) and "bag_player" in "\n".join(out[:-3])
    assert Path(module).resolve().is_relative_to(ws)  # the workspace's copy, not this checkout
    assert Path(found).resolve() == (prefix / "share" / "radar_lidar_calib").resolve()


def test_no_import_circle_in_the_package():
    """Every import of the package's modules, at the top or inside a function, forms no cycle."""
    import ast
    from graphlib import CycleError, TopologicalSorter

    root = Path(__file__).resolve().parents[1] / "radar_lidar_calib"
    files = {".".join(f.with_suffix("").relative_to(root.parent).parts).removesuffix(".__init__"): f
             for f in root.rglob("*.py")}
    graph = {}
    for mod, f in files.items():
        package = mod.split(".") if f.name == "__init__.py" else mod.split(".")[:-1]
        deps = set()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = ".".join(package[: len(package) - node.level + 1] + ([node.module] if node.module else []))
                deps |= {f"{base}.{a.name}" if f"{base}.{a.name}" in files else base for a in node.names}
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("radar_lidar_calib"):
                deps |= {f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in files else node.module
                         for a in node.names}
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names if a.name.startswith("radar_lidar_calib")}
        graph[mod] = {d for d in deps if d in files and d != mod}
    assert sum(map(len, graph.values())) > 50  # the graph was read at all
    try:
        tuple(TopologicalSorter(graph).static_order())
    except CycleError as exc:
        raise AssertionError(f"import circle: {' -> '.join(exc.args[1])}") from None
