from glob import glob

from setuptools import find_packages, setup

package_name = "juggler_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Robot juggler maintainers",
    maintainer_email="juggler@example.org",
    description="The juggler command line, launcher, launch file and the juggler's bag plots",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "juggler = juggler_bringup.cli:main",
        ],
    },
)
