"""pip install path for ROS-free machines (training, evaluation). ROS users build with colcon."""

from setuptools import find_packages, setup

setup(
    name="partmotion",
    version="0.1.0",
    description="Predict articulated-object part motion from two point-cloud frames",
    packages=find_packages(include=["partmotion_core*", "partmotion_ros*"]),
    package_data={"partmotion_core": ["checkpoints/*.pt", "checkpoints/*.md"]},
    python_requires=">=3.10",
    install_requires=[
        "numpy>=1.26",
        "scipy>=1.11",
        "torch>=2.3",
        "trimesh>=4.0",
        "yourdfpy>=0.0.56",
        "matplotlib>=3.8",
        "tqdm>=4.66",
    ],
    extras_require={"bags": ["rosbags>=0.10", "mcap>=1.1"]},
    entry_points={
        "console_scripts": [
            "partmotion-data = partmotion_core.data.cli:main",
            "partmotion-train = partmotion_core.apps.train:main",
            "partmotion-eval = partmotion_core.apps.evaluate:main",
            "partmotion-bag = partmotion_ros.tools.bag.cli:main",
            "partmotion-experiments = partmotion_core.apps.experiments:main",
            "partmotion-results = partmotion_core.apps.results:main",
        ]
    },
)
