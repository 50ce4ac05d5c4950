"""ament_python package dexrl_ros.

``colcon build`` on a real Jazzy install runs this file; setup.cfg puts the executables into
``lib/dexrl_ros`` where ``ros2 run dexrl_ros <executable>`` finds them. On this machine
(no colcon) the Makefile installs it editable into the venv and lays out the same ament prefix
with tools/ament_layout.py.
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "dexrl_ros"

# executable name -> module with main()
NODES = {
    "hand_driver": "dexrl_ros.nodes.hand_driver",
    "safety_monitor": "dexrl_ros.nodes.safety_monitor",
    "policy_executor": "dexrl_ros.nodes.policy_executor",
    "sample_collector": "dexrl_ros.nodes.sample_collector",
    "learner": "dexrl_ros.nodes.learner",
    "bag_replay": "dexrl_ros.nodes.bag_replay",
}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml")),
        ("share/" + PACKAGE + "/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="dexrl_ros developers",
    maintainer_email="dexrl@example.org",
    description="RL of dexterous manipulation primitives on an Allegro hand as a ROS 2 node graph",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [f"{exe} = {mod}:main" for exe, mod in NODES.items()]
        + ["dexrl = dexrl_ros.cli:main"],
    },
)
