from glob import glob

from setuptools import find_packages, setup

package_name = "tfnmpc_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "bench"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", sorted(glob("config/*.yaml") + glob("config/*.tif") + glob("config/*.npz")
                                                     + glob("config/*.geojson") + glob("config/*.kml")
                                                     + glob("config/*.md") + glob("config/*.json"))),
        ("share/" + package_name + "/launch", sorted(glob("launch/*.py"))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="tfnmpc_ros developers",
    maintainer_email="tfnmpc@example.invalid",
    description="Nonlinear model predictive terrain-following guidance for a tilt-rotor UAV (ROS 2)",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "tfnmpc = tfnmpc_ros.app.cli:main",
            "terrain_server = tfnmpc_ros.nodes.terrain_server:main",
            "guidance = tfnmpc_ros.nodes.guidance:main",
            "sim = tfnmpc_ros.nodes.sim:main",
            "mavlink_bridge = tfnmpc_ros.nodes.mavlink_bridge:main",
            "recorder = tfnmpc_ros.bag.recorder:main",
            "player = tfnmpc_ros.bag.player:main",
        ],
    },
)
