"""The juggler graph for a full ROS 2 Jazzy install (``ros2 launch``); the same nodes, params
files and overrides as ``juggler launch`` (juggler_bringup/launcher.py), which is what runs
where launch/launch_ros are not installed.

    ros2 launch juggler_bringup juggler.launch.py system:=spatial law:=modified
    ros2 launch juggler_bringup juggler.launch.py system:=line use_sim:=false  # real arm
    ros2 launch juggler_bringup juggler.launch.py record:=/tmp/run.mcap params_file:=my.yaml

Params files, in this order (later wins): share/juggler_bringup/config/graph.yaml,
<system>.yaml, cameras.yaml, vision.yaml, then ``params_file``; then system and law.
"""

from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from juggler_core import registry

SYSTEMS = registry.names()
LAWS = tuple(dict.fromkeys(law for name in SYSTEMS for law in registry.get(name).laws))


def params_files(system: str, extra: str) -> list[str]:
    config = os.path.join(get_package_share_directory("juggler_bringup"), "config")
    names = ("graph.yaml", f"{system}.yaml", "cameras.yaml", "vision.yaml")
    files = [os.path.join(config, name) for name in names
             if os.path.isfile(os.path.join(config, name))]
    if extra:
        files.append(extra)
    return files


def nodes(context, *_args, **_kwargs):
    system = LaunchConfiguration("system").perform(context)
    law = LaunchConfiguration("law").perform(context)
    extra = LaunchConfiguration("params_file").perform(context)
    use_sim = LaunchConfiguration("use_sim").perform(context).lower() in ("true", "1", "yes")
    record = LaunchConfiguration("record").perform(context)
    parameters = [*params_files(system, extra), {"system": system, "law": law}]
    graph = [
        ("juggler_vision", "vision_node", "vision_node"),
        ("juggler_control", "mirror_law_node", "mirror_law_node"),
    ]
    if use_sim:  # the simulated world and its stereo rig
        graph.append(("juggler_sim", "camera_node", "camera_node"))
        graph.append(("juggler_sim", "sim_node", "sim_node"))
    actions = [
        Node(package=package, executable=executable, name=name, parameters=parameters,
             output="screen", emulate_tty=True)
        for package, executable, name in graph
    ]
    if record:
        actions.insert(0, Node(package="juggler_bag", executable="recorder_node",
                               name="recorder", arguments=["--all", "-o", record],
                               parameters=parameters, output="screen"))
    return actions


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument("system", default_value="spatial", choices=list(SYSTEMS),
                              description="which juggler"),
        DeclareLaunchArgument("law", default_value="original", choices=list(LAWS),
                              description="mirror law of mirror_law_node"),
        DeclareLaunchArgument("use_sim", default_value="true",
                              description="false: no sim_node (a real arm and cameras)"),
        DeclareLaunchArgument("params_file", default_value="",
                              description="extra params file for every node"),
        DeclareLaunchArgument("record", default_value="",
                              description="record every topic to this .mcap file"),
        OpaqueFunction(function=nodes),
    ])
