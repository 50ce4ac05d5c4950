"""The colcon install path of README.md ("Building with colcon"), for real: colcon from PyPI
(requirements/colcon.txt) builds a copy of the repository with the README's own command, plain
and with --symlink-install, against the venv as the ROS underlay; then, from each install space
and with only the environment ``install/setup.sh`` gives, the installed copy is what runs (modules,
config files, executables and the dexrl_msgs libraries come from the workspace, never from this
checkout), the installed launcher runs config/graph.yaml with the kinematic backend until episodes
are recorded, and the installed bag_replay plays one of those bags to a subscriber.

colcon is installed once per version of requirements/colcon.txt into build/colcon-<hash> (with
``pip install --no-deps --target``) and run by the venv's Python with that folder on PYTHONPATH,
as a ROS install runs colcon with the Python its ROS packages live in. What colcon needs besides
the pinned packages comes with the venv; a missing or unfit one fails the test, named.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent.parent
VENV = Path(sys.prefix)
REQUIREMENTS = ROOT / "requirements" / "colcon.txt"
PY = f"python{sys.version_info.major}.{sys.version_info.minor}"
GRAPH_NODES = ("hand_driver", "safety_monitor", "sample_collector", "learner", "policy_executor")


def _tail(text, n=3000):
    return text[-n:] if len(text) > n else text


def _run(cmd, timeout, **kw) -> subprocess.CompletedProcess:
    """subprocess.run in a session of its own, the whole session killed on a timeout or any
    other interruption (colcon's cmake, make and compilers are grandchildren)."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            **kw)
    try:
        out, err = proc.communicate(timeout=timeout)
    except BaseException:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        raise
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


# -- colcon from PyPI --------------------------------------------------------------------------

#: run by the venv's Python with the colcon folder on PYTHONPATH: every requirement of every
#: distribution in that folder must be met by what this Python sees (the folder or the venv)
_CHECK_REQUIREMENTS = r"""
import importlib.metadata as md
import re
import sys

try:
    from packaging.requirements import Requirement
except ImportError:
    print("packaging (needed by colcon-core and by this check) is not importable")
    sys.exit(1)

def canonical(name):
    return re.sub(r"[-_.]+", "-", name).lower()

have = {}
for d in md.distributions():
    if d.metadata["Name"]:
        have.setdefault(canonical(d.metadata["Name"]), d)
problems = []
for d in md.distributions(path=[sys.argv[1]]):
    for text in d.requires or ():
        req = Requirement(text)
        if req.marker is not None and not req.marker.evaluate({"extra": ""}):
            continue
        got = have.get(canonical(req.name))
        who = f"{d.metadata['Name']} {d.version}"
        if got is None:
            problems.append(f"{req.name} (required by {who}: '{text}') is not installed")
        elif req.specifier and not req.specifier.contains(got.version, prereleases=True):
            problems.append(f"{req.name} {got.version} does not meet '{text}' (required by {who})")
for mod in ("colcon_core", "colcon_ros", "colcon_cmake", "colcon_python_setup_py", "catkin_pkg", "em", "yaml"):
    try:
        __import__(mod)
    except Exception as exc:
        problems.append(f"import {mod} fails: {type(exc).__name__}: {exc}")
print("\n".join(sorted(set(problems))))
sys.exit(1 if problems else 0)
"""


def _colcon_dir() -> Path:
    digest = hashlib.sha256(REQUIREMENTS.read_bytes()).hexdigest()[:12]
    return ROOT / "build" / f"colcon-{digest}"


def _install_colcon(target: Path) -> bool:
    """pip install --no-deps --target <target> -r requirements/colcon.txt, unless done before.
    Installed into a scratch folder renamed at the end, so an interrupted install is never
    taken for a finished one; a lock keeps parallel test processes from installing twice.
    Returns whether it installed."""
    target.parent.mkdir(parents=True, exist_ok=True)
    with open(target.parent / f"{target.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if target.is_dir():
            return False
        for old in target.parent.glob(f"{target.name}.partial-*"):  # left by an interrupted install
            shutil.rmtree(old, ignore_errors=True)
        scratch = target.parent / f"{target.name}.partial-{os.getpid()}"
        r = _run([sys.executable, "-m", "pip", "install", "--disable-pip-version-check", "-q",
                  "--no-deps", "--target", str(scratch), "-r", str(REQUIREMENTS)], timeout=600)
        if r.returncode != 0:
            shutil.rmtree(scratch, ignore_errors=True)
            err = "\n".join(line for line in r.stderr.splitlines() if "is ignored" not in line)
            pytest.fail(f"pip could not install colcon from {REQUIREMENTS.name} into {target}:\n{_tail(err)}")
        scratch.rename(target)
        return True


@pytest.fixture(scope="module")
def colcon():
    """The colcon folder (installed if new), checked: every requirement of the colcon packages
    is met by the venv or the folder, else the test fails naming what is missing."""
    target = _colcon_dir()
    t0 = time.monotonic()
    installed = _install_colcon(target)
    print(f"colcon: {'installed into' if installed else 'reusing'} {target} ({time.monotonic() - t0:.1f} s)")
    r = subprocess.run([sys.executable, "-c", _CHECK_REQUIREMENTS, str(target)], capture_output=True, text=True,
                       env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(target)}, timeout=120)
    if r.returncode != 0:
        pytest.fail(f"colcon ({target}) cannot run with this venv ({VENV}):\n{r.stdout}{_tail(r.stderr)}")
    return target


# -- the workspace -----------------------------------------------------------------------------

def _readme_commands():
    """The README's colcon build command lines: (plain, symlink), from its "Building with colcon"
    block (the symlink one is the commented alternative)."""
    text = (ROOT / "README.md").read_text()
    found = re.findall(r"^(#\s*)?(colcon build\b.*)$", text, flags=re.M)
    plain = [cmd.strip() for hash_, cmd in found if not hash_ and "--symlink-install" not in cmd]
    symlink = [cmd.strip() for hash_, cmd in found if "--symlink-install" in cmd]
    assert len(plain) == 1 and len(symlink) == 1, f"README.md: expected one colcon build command and one " \
        f"--symlink-install variant, found {found}"
    return plain[0], symlink[0]


def _copy_tracked(dst: Path):
    """The files git tracks (so no build output or other local junk), as they are in the work tree."""
    r = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"{ROOT} is not a git work tree (git ls-files: {r.stderr.decode().strip()}): "
                    "cannot tell which files form the repository")
    n = 0
    for rel in filter(None, r.stdout.decode().split("\0")):
        src = ROOT / rel
        if not (src.exists() or src.is_symlink()):
            continue  # deleted in the work tree
        (dst / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dst / rel, follow_symlinks=False)
        n += 1
    assert (dst / "package.xml").is_file() and (dst / "msg_defs" / "package.xml").is_file(), n


def _underlay(home: Path) -> dict:
    """A minimal environment with the venv as the ROS underlay, as /opt/ros/jazzy/setup.sh gives."""
    return {"HOME": str(home), "PATH": f"{VENV / 'bin'}:/usr/bin:/bin",
            "AMENT_PREFIX_PATH": str(VENV), "CMAKE_PREFIX_PATH": str(VENV)}


def _sourced(ws: Path, base: dict) -> dict:
    """The environment after '. install/setup.sh' on top of ``base``, and nothing else."""
    r = subprocess.run(["sh", "-c", '. "$1/install/setup.sh" && env -0', "sh", str(ws)], env=base, cwd=ws,
                       capture_output=True, timeout=60)
    assert r.returncode == 0, f"sourcing {ws}/install/setup.sh failed: {r.stderr.decode()}"
    env = dict(kv.split("=", 1) for kv in r.stdout.decode().split("\0") if "=" in kv)
    for k in ("PWD", "OLDPWD", "SHLVL", "_"):
        env.pop(k, None)
    return env


#: run in the sourced environment: where the installed packages and their files are found
_WHERE = """
import json, os
import dexrl_msgs, dexrl_ros
from dexrl_msgs.msg import TaskState
from rclpy.type_support import check_for_type_support
from dexrl_ros import resources
from dexrl_ros.learning import config as lc
from dexrl_ros.sim import config as sc
check_for_type_support(TaskState)  # loads the dexrl_msgs C libraries
libs = sorted({line.split()[-1] for line in open("/proc/self/maps") if "dexrl_msgs" in line})
print(json.dumps({
    "dexrl_ros": dexrl_ros.__file__, "dexrl_msgs": dexrl_msgs.__file__, "libs": libs,
    "graph": str(resources.config_file("graph.yaml")), "learning": str(lc.default_path()),
    "sim": str(sc.default_config_path()), "msg_dir": str(resources.msg_dir()),
    "launch": str(resources.launch_file("stabilize.launch.py")),
    "executables": {exe: str(resources.executable(exe)) for exe in resources.EXECUTABLES},
}))
"""


def _is_under(path, folder) -> bool:
    return Path(os.path.realpath(path)).is_relative_to(os.path.realpath(folder))


def _check_msgs_libraries(paths, ws: Path, who: str):
    """The dexrl_msgs files mapped into a process (``paths``, from /proc/<pid>/maps): its Python
    extension modules are the workspace's. Its shared libraries (libdexrl_msgs__*.so, found
    through LD_LIBRARY_PATH) are the workspace's or the underlay's: the venv holds a dexrl_msgs
    built from the same msg_defs (make setup), and ros-wheels-bootstrapper 0.1.2 re-executes
    Python with LD_LIBRARY_PATH rebuilt from a set, so whether install/dexrl_msgs/lib comes before
    the venv's lib in it differs from process to process (a real /opt/ros underlay has neither)."""
    ext = [p for p in paths if "/dexrl_msgs_s__" in p]
    shared = [p for p in paths if "/libdexrl_msgs__" in p]
    assert ext and shared, f"{who}: no dexrl_msgs libraries loaded: {paths}"
    for p in paths:
        if p in shared and Path(p).parent == VENV / "lib":
            continue
        assert _is_under(p, ws), f"{who} loaded {p}: neither from the workspace {ws} nor the underlay {VENV}"
        _not_from_checkout(p)


def _not_from_checkout(path):
    real = Path(os.path.realpath(path))
    assert not real.is_relative_to(ROOT), f"{path} is {real}: from the source checkout {ROOT}, not the workspace"


# -- processes ---------------------------------------------------------------------------------

def _children(pid):
    """{pid: (start time, argv)} of the live child processes of ``pid``."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            fields = stat[stat.rindex(")") + 2:].split()
            if int(fields[1]) == pid:
                argv = (d / "cmdline").read_bytes().decode(errors="replace").split("\0")[:-1]
                out[int(d.name)] = (fields[19], argv)
        except (OSError, ValueError):
            continue
    return out


def _start_time(pid):
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        return stat[stat.rindex(")") + 2:].split()[19]
    except (OSError, ValueError):
        return None


def _stop(proc: subprocess.Popen, grace: float, leftovers=None):
    """SIGINT to ``proc`` (a session leader), then SIGKILL after ``grace`` s; then SIGKILL to
    every process of ``leftovers`` ({pid: (start time, argv)}, each its own session) still alive."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(grace)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    for pid, (started, _) in (leftovers or {}).items():
        if _start_time(pid) == started:  # still that process, not a recycled pid
            try:
                os.killpg(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


# -- the test ----------------------------------------------------------------------------------

@pytest.mark.timeout(900)
@pytest.mark.parametrize("mode", ["plain", "symlink"])
def test_colcon_build_and_installed_graph(mode, colcon, ros_env, rclpy_context, tmp_path):
    plain_cmd, symlink_cmd = _readme_commands()
    cmd = shlex.split(plain_cmd if mode == "plain" else symlink_cmd)
    ws = tmp_path / "ws"
    _copy_tracked(ws / "src" / "dexrl_ros")
    home = tmp_path / "home"
    home.mkdir()
    base = _underlay(home)

    # build, with the README's command, colcon run by the venv's Python
    t0 = time.monotonic()
    r = _run([sys.executable, "-m", *cmd], timeout=600, cwd=ws, env={**base, "PYTHONPATH": str(colcon)})
    t_build = time.monotonic() - t0
    out = r.stdout + r.stderr
    assert r.returncode == 0, f"{' '.join(cmd)} failed (exit {r.returncode}):\n{_tail(out)}"
    assert "Exception loading extension" not in out, f"colcon could not load an extension:\n{_tail(out)}"
    for pkg in ("dexrl_msgs", "dexrl_ros"):
        assert f"Finished <<< {pkg}" in out, f"{' '.join(cmd)} did not build {pkg}:\n{_tail(out)}"
        assert (ws / "install" / pkg / "share/ament_index/resource_index/packages" / pkg).is_file(), pkg
    assert "2 packages finished" in out, f"expected exactly dexrl_msgs and dexrl_ros to be built:\n{_tail(out)}"
    install = ws / "install"

    # the installed copy is what runs, with only install/setup.sh's environment
    env = {**_sourced(ws, base), "ROS_DOMAIN_ID": ros_env["ROS_DOMAIN_ID"],
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PYTHONUNBUFFERED": "1"}
    assert "PYTHONPATH" in env and "AMENT_PREFIX_PATH" in env, env
    r = subprocess.run([sys.executable, "-c", _WHERE], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, f"the installed packages do not work (import, finding files):\n{_tail(r.stderr)}"
    where = json.loads(r.stdout.splitlines()[-1])
    share = install / "dexrl_ros" / "share" / "dexrl_ros"
    code_home = ws / "src" / "dexrl_ros" if mode == "symlink" else install / "dexrl_ros"
    assert _is_under(where["dexrl_ros"], code_home), f"dexrl_ros is imported from {where['dexrl_ros']}, not {code_home}"
    assert _is_under(where["dexrl_msgs"], ws), f"dexrl_msgs is imported from {where['dexrl_msgs']}, not {ws}"
    _check_msgs_libraries(where["libs"], ws, "the installed dexrl_msgs")
    expected = {
        "graph": ("resources.config_file('graph.yaml')", share / "config" / "graph.yaml"),
        "learning": ("learning.config.default_path()", share / "config" / "learning.yaml"),
        "sim": ("sim.config.default_config_path()", share / "config" / "sim.yaml"),
        "launch": ("resources.launch_file('stabilize.launch.py')", share / "launch" / "stabilize.launch.py"),
        "msg_dir": ("resources.msg_dir()", install / "dexrl_msgs" / "share" / "dexrl_msgs" / "msg"),
    }
    for key, (what, want) in expected.items():
        assert where[key] == str(want), f"{what} is {where[key]}, not the installed {want}"
    for exe, path in where["executables"].items():
        want = install / "dexrl_ros" / "lib" / "dexrl_ros" / exe
        assert path == str(want), f"resources.executable({exe!r}) is {path}, not the installed {want}"
    for path in [where["dexrl_ros"], where["dexrl_msgs"], where["graph"], where["learning"],
                 where["sim"], where["msg_dir"], *where["executables"].values()]:
        _not_from_checkout(path)

    # the installed launcher (the installed `dexrl`, as `ros2 run dexrl_ros dexrl` finds it)
    # runs the installed graph until episodes are recorded
    run = tmp_path / "run"
    run.mkdir()
    bags = run / "bags"
    launch_cmd = [where["executables"]["dexrl"], "launch", where["graph"],
                  "--set", "hand_driver:backend:=kinematic",
                  "--set", f"sample_collector:output_dir:={bags}", "--set", "sample_collector:run_name:=run"]
    log_path = run / "launch.log"
    t1 = time.monotonic()
    nodes = {}
    with open(log_path, "w") as log:
        launcher = subprocess.Popen(launch_cmd, cwd=run, env=env, stdout=log, stderr=subprocess.STDOUT,
                                    start_new_session=True)
        try:
            deadline = time.monotonic() + 180
            episodes = []
            while time.monotonic() < deadline and launcher.poll() is None:
                nodes.update(_children(launcher.pid))
                episodes = sorted((bags / "run").glob("episode_*/metadata.yaml"))
                if len(episodes) >= 2 and len(nodes) >= len(GRAPH_NODES):
                    break
                time.sleep(0.2)
            nodes.update(_children(launcher.pid))
            alive = launcher.poll() is None
            assert alive, f"the installed graph ended (exit {launcher.returncode}):\n{_tail(log_path.read_text())}"
            assert episodes, f"no episode recorded in 180 s under {bags}:\n{_tail(log_path.read_text())}"
            t_episode = time.monotonic() - t1
            # every node of the graph is the installed executable, with the installed parameter file
            # and the workspace's dexrl_msgs libraries
            started = {Path(argv[1]).name: (pid, argv) for pid, (_, argv) in nodes.items() if len(argv) > 1}
            assert set(GRAPH_NODES) <= set(started), started
            for name in GRAPH_NODES:
                pid, argv = started[name]
                assert argv[1] == where["executables"][name], argv
                params = Path(argv[argv.index("--params-file") + 1])
                assert _is_under(params, ws), argv
                _not_from_checkout(params)
                libs = {line.split()[-1] for line in Path(f"/proc/{pid}/maps").read_text().splitlines()
                        if "dexrl_msgs" in line}
                _check_msgs_libraries(sorted(libs), ws, f"node {name}")
        finally:
            nodes.update(_children(launcher.pid) if launcher.poll() is None else {})
            _stop(launcher, 40.0, nodes)
    text = log_path.read_text()
    assert "died unexpectedly" not in text, _tail(text)

    # the installed bag_replay plays a recorded episode to a subscriber of this test
    from dexrl_msgs.msg import TaskState
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    def task_states(meta):
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        return sum(t["message_count"] for t in info["topics_with_message_count"]
                   if t["topic_metadata"]["name"] == "/task_state")

    episode, count = next(((m.parent, task_states(m)) for m in episodes if task_states(m) > 0), (None, 0))
    assert episode is not None, f"no recorded episode has task states: {episodes}"
    import rclpy

    received = []
    node = rclpy.create_node("colcon_replay_probe", context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    try:
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(TaskState, "/replay/task_state", received.append, qos)
        executor.add_node(node)
        replay_cmd = [where["executables"]["bag_replay"], "--ros-args", "--params-file",
                      str(share / "config" / "bag_replay.yaml"), "-p", f"bag:={episode}", "-p", "rate:=0.0",
                      "-p", "topics:=/task_state", "-p", "remap:=/task_state:=/replay/task_state",
                      "-p", "wait_for_subscribers:=1", "-p", "wait_timeout:=60.0"]
        t2 = time.monotonic()
        with open(run / "replay.log", "w") as log:
            replay = subprocess.Popen(replay_cmd, cwd=run, env=env, stdout=log, stderr=subprocess.STDOUT,
                                      start_new_session=True)
            try:
                deadline, ended = time.monotonic() + 120, None
                while time.monotonic() < deadline:
                    executor.spin_once(timeout_sec=0.05)
                    if replay.poll() is not None:
                        ended = ended or time.monotonic()
                        if len(received) >= count or time.monotonic() - ended > 3.0:
                            break  # all arrived, or 3 s for what was still in flight
            finally:
                _stop(replay, 10.0)
        t_replay = time.monotonic() - t2
    finally:
        executor.shutdown()
        node.destroy_node()
    rtext = (run / "replay.log").read_text()
    assert replay.returncode == 0, f"bag_replay failed (exit {replay.returncode}):\n{_tail(rtext)}"
    assert f"published {count} messages" in rtext, _tail(rtext)
    assert len(received) == count, f"received {len(received)} of the {count} task states of {episode}:\n{rtext}"
    print(f"colcon {mode}: build {t_build:.1f} s, graph start to >= 2 episodes {t_episode:.1f} s, "
          f"replay {t_replay:.1f} s ({count} task states)")
