from setuptools import find_packages, setup

package_name = "juggler_bag"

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
    description="rosbag2-compatible MCAP tooling: writer, reader, recorder, player, info",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "recorder_node = juggler_bag.recorder_node:main",
            "player_node = juggler_bag.player_node:main",
        ],
    },
)
