"""Launch terrain_server, guidance and sim (full ROS 2 installs with launch_ros).

    ros2 launch tfnmpc_ros tfnmpc.launch.py mode:=accelerated

mode: realtime (default) or accelerated (sim publishes /clock; every node then uses sim time).
The `tfnmpc mission` command (tfnmpc_ros/launcher.py) does the same without launch_ros and prints
run metrics.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

from launch import LaunchDescription


def generate_launch_description():
    config = os.path.join(get_package_share_directory("tfnmpc_ros"), "config")
    mode = LaunchConfiguration("mode")
    use_sim_time = PythonExpression(["'", mode, "' == 'accelerated'"])

    def node(name, extra=None):
        params = [os.path.join(config, "vehicle.yaml"), os.path.join(config, f"{name}.yaml"),
                  {"use_sim_time": use_sim_time}]
        if extra:
            params.append(extra)
        return Node(package="tfnmpc_ros", executable=name, name=name, output="screen", parameters=params)

    sim = node("sim", {"node.mode": mode})
    return LaunchDescription([
        DeclareLaunchArgument("mode", default_value="realtime", description="realtime or accelerated"),
        node("terrain_server"),
        node("guidance"),
        sim,
        # End of the path: sim exits 0, stop the rest.
        RegisterEventHandler(OnProcessExit(target_action=sim, on_exit=[EmitEvent(event=Shutdown())])),
    ])
