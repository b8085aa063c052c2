from glob import glob

from setuptools import find_packages, setup

package_name = "fliptail"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=["fliptail_sim", "fliptail_sim.*", "fliptail_control", "fliptail_control.*"]),
    package_data={"fliptail_sim.ros": ["fastdds_profile.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="fliptail developers",
    maintainer_email="fliptail@example.com",
    description="Natural-oscillation control of a multi-link swimmer (ROS 2 Jazzy, Python).",
    license="Apache-2.0",
    python_requires=">=3.10",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "fliptail = fliptail_control.cli:main",
            "simulator = fliptail_sim.ros.simulator_node:main",
            "controller = fliptail_control.ros.controller_node:main",
            "designer = fliptail_control.ros.designer_node:main",
        ],
    },
)
