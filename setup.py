"""ament_python setup for viewsel_ros (colcon build, or `pip install -e .` into .venv)."""

from glob import glob

from setuptools import Extension, find_packages, setup

PACKAGE = "viewsel_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench", "tools"]),
    package_data={PACKAGE: ["models/*.onnx", "models/NOTICE", "models/*.txt", "viz/report/*.css", "viz/report/*.js"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml"))),
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.launch.py"))),
        (f"share/{PACKAGE}/models", sorted(glob(f"{PACKAGE}/models/*.onnx") + glob(f"{PACKAGE}/models/NOTICE"))),
    ],
    # the SVM solver's iterations (viewsel_ros/learn/smo.py) and the forest's node SVMs (viewsel_ros/learn/forest.py):
    # plain C on the CPython API, no numpy headers; no fused multiply-add, so their arithmetic is the one the
    # solver is specified by, on every CPU
    ext_modules=[Extension(f"{PACKAGE}.learn.{name}", [f"{PACKAGE}/learn/{name}.c"],
                           depends=[f"{PACKAGE}/learn/smo_core.h", f"{PACKAGE}/learn/pybufs.h"],
                           extra_compile_args=["-O3", "-ffp-contract=off"])
                 for name in ("smo_loop", "forest_node")],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="viewsel_ros maintainers",
    maintainer_email="viewsel@example.com",
    description="Viewpoint selection for visual failure detection (ROS 2 Jazzy).",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "viewsel = viewsel_ros.cli.main:main",
            "verifier = viewsel_ros.nodes.verifier:main",
            "collector = viewsel_ros.nodes.collector:main",
            "replay_rig = viewsel_ros.nodes.replay_rig:main",
            "sim_rig = viewsel_ros.nodes.sim_rig:main",
        ],
    },
)
