"""ament_python setup for gem_occ_ros (also installs editable into a plain venv via `make venv`)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "gem_occ_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["gem_occ_ros", "gem_occ_ros.*", "msg_adapters", "msg_adapters.*"]),
    package_data={"gem_occ_ros": ["predictor/weights/*.pt", "predictor/weights/*.md"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml") + glob("config/*.rviz")),
        (f"share/{PACKAGE}/config/label_maps", glob("config/label_maps/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="gem_occ_ros developers",
    maintainer_email="gem-occ@example.invalid",
    description="GEM-Occ online semantic Gaussian occupancy mapping for ROS 2",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            "gem_occ_node = gem_occ_ros.ros.node:main",
            "gem-occ = gem_occ_ros.cli:main",
        ],
    },
)
