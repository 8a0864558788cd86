"""ament_python package: installs with colcon (ROS) and with pip (venv)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "tensegrity_eval"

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
    install_requires=["setuptools", "numpy", "scipy", "PyYAML", "mcap", "rosbags", "matplotlib", "tqdm", "SALib"],
    extras_require={"dask": ["distributed"]},  # the Dask engine (version pinned in constraints.txt)
    zip_safe=True,
    # colcon test runs pytest on packages that declare it (setup.cfg [tool:pytest])
    tests_require=["pytest"],
    maintainer="Tensegrity robustness maintainers",
    maintainer_email="maintainers@tensegrity-robustness.org",
    description="Robustness evaluation of rolling gaits: gait executor, sampling campaigns, MCAP logs, reports.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "tensegrity-eval = tensegrity_eval.cli:main",
            "eval_node = tensegrity_eval.nodes.eval_node:main",
            "navigator = tensegrity_eval.nodes.navigator_node:main",
        ],
    },
)
