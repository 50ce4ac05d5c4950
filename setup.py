"""ament_python package dexrl_ros.

``colcon build`` on a real Jazzy install runs this file; setup.cfg puts the executables into
``lib/dexrl_ros`` where ``ros2 run dexrl_ros <executable>`` finds them, and the data files into
``share/dexrl_ros`` (found at run time by dexrl_ros.resources). The Makefile installs it editable
into the venv and lays out the same ament prefix with tools/ament_layout.py; test/install builds
it with colcon, plain and --symlink-install.
"""

import os
import runpy
from glob import glob

from setuptools import find_packages, setup

HERE = os.path.dirname(os.path.abspath(__file__))
# the one list of executables (executable name -> module with main()), read without importing
# the package (its dependencies need not be installed to build it)
RESOURCES = runpy.run_path(os.path.join(HERE, "dexrl_ros", "resources.py"))
PACKAGE = RESOURCES["PACKAGE"]
EXECUTABLES = RESOURCES["EXECUTABLES"]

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
        "console_scripts": [f"{exe} = {mod}:main" for exe, mod in EXECUTABLES.items()],
    },
)
