"""The ament packages are well formed: manifests parse with catkin_pkg, build types are right,
the venv is laid out the way `ros2 run` looks for the package."""

import subprocess
import sys
from pathlib import Path

import pytest
from catkin_pkg.package import parse_package

ROOT = Path(__file__).resolve().parent.parent
PREFIX = Path(sys.prefix)
EXECUTABLES = ["hand_driver", "safety_monitor", "policy_executor", "sample_collector", "learner", "bag_replay", "dexrl"]


def test_dexrl_ros_manifest():
    pkg = parse_package(str(ROOT / "package.xml"))
    assert pkg.name == "dexrl_ros"
    assert pkg.package_format == 3
    assert pkg.get_build_type() == "ament_python"
    exec_deps = {d.name for d in pkg.exec_depends}
    for dep in ["rclpy", "std_msgs", "sensor_msgs", "diagnostic_msgs", "std_srvs", "dexrl_msgs",
                "python3-numpy", "python3-scipy"]:
        assert dep in exec_deps, dep
    assert "python3-pytest" in {d.name for d in pkg.test_depends}


def test_dexrl_msgs_manifest():
    pkg = parse_package(str(ROOT / "msg_defs" / "package.xml"))
    assert pkg.name == "dexrl_msgs"
    assert pkg.get_build_type() == "ament_cmake"
    assert "rosidl_interface_packages" in {g.name for g in pkg.member_of_groups}


def test_setup_cfg_puts_scripts_where_ros2_run_looks():
    text = (ROOT / "setup.cfg").read_text()
    assert "script_dir=$base/lib/dexrl_ros" in text
    assert "install_scripts=$base/lib/dexrl_ros" in text


@pytest.mark.parametrize("exe", EXECUTABLES)
def test_executable_in_ament_prefix_and_on_path(exe):
    assert (PREFIX / "share/ament_index/resource_index/packages/dexrl_ros").is_file()
    assert (PREFIX / "share/dexrl_ros/package.xml").is_file()
    for path in (PREFIX / "lib/dexrl_ros" / exe, PREFIX / "bin" / exe):
        assert path.exists(), path
        assert path.stat().st_mode & 0o111, f"{path} is not executable"


def test_ament_index_finds_package():
    env_prefix = {"AMENT_PREFIX_PATH": str(PREFIX)}
    code = ("from ament_index_python.packages import get_package_prefix, get_package_share_directory;"
            "print(get_package_prefix('dexrl_ros')); print(get_package_share_directory('dexrl_ros'))")
    out = subprocess.run([sys.executable, "-c", code], env={**env_prefix, "PATH": "/usr/bin:/bin"},
                         capture_output=True, text=True, check=True).stdout.split()
    assert Path(out[0]).resolve() == PREFIX.resolve()
    assert (Path(out[1]) / "config").is_dir()
