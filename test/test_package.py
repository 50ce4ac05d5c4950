"""The ament packages are well formed: manifests parse with catkin_pkg, build types are right,
the venv is laid out the way `ros2 run` and `ros2 launch` look for the package, and every shipped
file is found through dexrl_ros.resources, also from an installed copy of the package (the
colcon builds themselves: test/install/test_colcon.py)."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from catkin_pkg.package import parse_package

from dexrl_ros import resources

ROOT = Path(__file__).resolve().parent.parent
PREFIX = Path(sys.prefix)
EXECUTABLES = list(resources.EXECUTABLES)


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


def test_venv_layout_is_visible_to_ros2launch():
    """ros2 launch finds a launch file by os.walk of share/<pkg>, which does not follow a
    symlinked directory: config/ and launch/ are real folders of per-file links."""
    share = PREFIX / "share" / "dexrl_ros"
    for folder, pattern in (("launch", "*.launch.py"), ("config", "*.yaml")):
        assert (share / folder).is_dir() and not (share / folder).is_symlink(), folder
        for f in (ROOT / folder).glob(pattern):
            link = share / folder / f.name
            assert link.is_symlink() and link.resolve() == f.resolve(), link
    walked = {name for _, _, files in os.walk(share) for name in files}
    assert "stabilize.launch.py" in walked and "graph.yaml" in walked and "learning.yaml" in walked


_INSTALLED = """
import json
from dexrl_ros import resources
from dexrl_ros.learning import config as lc
from dexrl_ros.sim import config as sc
print(json.dumps({"learning": lc.default_path(), "sim": sc.default_config_path(),
                  "p_desired": sc.load_config(None)["task"]["p_desired"],
                  "stab": sorted(lc.load_config()["stabilisation"]),
                  "module": resources.__file__}))
"""


def test_an_installed_copy_finds_its_config_through_the_ament_index(tmp_path):
    """A plain install (as colcon makes it: modules in site-packages, data in share/dexrl_ros)
    reads the shipped learning.yaml and sim.yaml of its prefix -- including an edit of sim.yaml,
    which load_config(None) used to ignore (it returned the Python defaults)."""
    prefix = tmp_path / "install"
    site = prefix / "lib" / "python3.11" / "site-packages"
    shutil.copytree(ROOT / "dexrl_ros", site / "dexrl_ros", ignore=shutil.ignore_patterns("__pycache__"))
    share = prefix / "share" / "dexrl_ros"
    (share / "config").mkdir(parents=True)
    for f in (ROOT / "config").glob("*.yaml"):
        shutil.copy(f, share / "config")
    sim = yaml.safe_load((share / "config" / "sim.yaml").read_text())
    sim["task"]["p_desired"] = 123.0
    (share / "config" / "sim.yaml").write_text(yaml.safe_dump(sim))
    marker = prefix / "share/ament_index/resource_index/packages/dexrl_ros"
    marker.parent.mkdir(parents=True)
    marker.write_text("")
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(site), "AMENT_PREFIX_PATH": f"{prefix}:{PREFIX}"}
    r = subprocess.run([sys.executable, "-c", _INSTALLED], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    import json

    got = json.loads(r.stdout.splitlines()[-1])
    assert Path(got["module"]).is_relative_to(site)  # the copy runs, not the source tree
    assert got["learning"] == str(share / "config" / "learning.yaml")
    assert got["sim"] == str(share / "config" / "sim.yaml")
    assert got["p_desired"] == 123.0
    assert got["stab"] == ["learner", "samples_per_iteration", "steps_per_episode"]


def test_lookup_errors_name_every_place_looked(monkeypatch, tmp_path):
    monkeypatch.setattr(resources, "candidates", lambda package=resources.PACKAGE: [tmp_path / "a", tmp_path / "b"])
    with pytest.raises(FileNotFoundError) as err:
        resources.config_file("learning.yaml")
    assert str(tmp_path / "a") in str(err.value) and str(tmp_path / "b") in str(err.value)
    assert "config/learning.yaml" in str(err.value)
    with pytest.raises(FileNotFoundError, match="nowhere.yaml"):
        resources.find_file("nowhere.yaml", search=[tmp_path])
    monkeypatch.undo()
    # in this checkout, the source tree answers (no AMENT_PREFIX_PATH needed), and a shipped file
    # named relative to the package root is found from any folder
    assert resources.config_file("graph.yaml").read_bytes() == (ROOT / "config" / "graph.yaml").read_bytes()
    assert resources.find_file("config/hand_driver.yaml", search=[tmp_path]).read_bytes() == \
        (ROOT / "config" / "hand_driver.yaml").read_bytes()
    assert (resources.msg_dir() / "TaskState.msg").is_file()
