from setuptools import find_packages, setup

package_name = "juggler_foxglove"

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
    description="Live view of the juggler graph in Foxglove: a WebSocket bridge forwarding raw CDR",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "foxglove_bridge = juggler_foxglove.bridge_node:main",
        ],
    },
)
