
from setuptools import find_packages, setup

package_name = "juggler_control"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Robot juggler maintainers",
    maintainer_email="juggler@example.org",
    description="Mirror-law controllers, return maps, stability analysis, control node",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "mirror_law_node = juggler_control.control_node:main",
            "ros2_control_bridge = juggler_control.ros2_control_bridge:main",
        ],
    },
)
