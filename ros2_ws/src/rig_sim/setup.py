from setuptools import find_packages, setup

package_name = "rig_sim"

setup(
    name=package_name,
    version="0.2.0",
    packages=find_packages(exclude=["test"]),
    package_data={"rig_sim.core.kernel": ["suspension_kernel.c", "vehicle_kernel.c"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="drive-file suite developers",
    maintainer_email="dev@example.org",
    description="Emulated servo-hydraulic rig controller for drive-file iteration.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "rig_sim = rig_sim.cli:main",
        ],
    },
)
