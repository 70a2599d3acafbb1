from setuptools import find_packages, setup

package_name = "ilc_drivefile"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={"ilc_drivefile.data": ["default_target.rsp", "full_vehicle_target.rsp", "example_set/*.rsp",
                                         "example_set/schedule.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="drive-file suite developers",
    maintainer_email="dev@example.org",
    description="Drive-file development by iterative learning control (classical ILC and QNILC).",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "iterate = ilc_drivefile.iterate:main",
            "runs = ilc_drivefile.runs_cli:main",
        ],
    },
)
