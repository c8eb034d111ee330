
from setuptools import find_packages, setup

package_name = "juggler_sim"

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
    description="Simulated juggler world: ball flight, impacts, servo dynamics, cameras",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim_node = juggler_sim.sim_node:main",
            "camera_node = juggler_sim.camera_node:main",
        ],
    },
)
