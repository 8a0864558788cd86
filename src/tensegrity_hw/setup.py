"""ament_python package: installs with colcon (ROS) and with pip (venv)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "tensegrity_hw"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*")),
        (f"share/{PACKAGE}/config", glob("config/*")),
    ],
    install_requires=["setuptools", "numpy", "pyserial", "scipy", "PyYAML"],
    zip_safe=True,
    # colcon test runs pytest on packages that declare it (setup.cfg [tool:pytest])
    tests_require=["pytest"],
    maintainer="Tensegrity robustness maintainers",
    maintainer_email="maintainers@tensegrity-robustness.org",
    description="STM32 Bluetooth hardware node of the six-strut tensegrity robot (serial protocol, firmware emulator).",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "hw_node = tensegrity_hw.hw_node:main",
            "stm32_emulator = tensegrity_hw.emulator:main",
            "sim_operator = tensegrity_hw.sim_operator:main",
        ],
    },
)
