from setuptools import find_packages, setup

package_name = "juggler_vision"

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
    description="Stereo ball detection, triangulation and a Kalman filter, and the vision node",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "vision_node = juggler_vision.vision_node:main",
        ],
    },
)
