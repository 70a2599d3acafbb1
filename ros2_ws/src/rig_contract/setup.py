from setuptools import find_packages, setup

package_name = "rig_contract"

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
    maintainer="drive-file suite developers",
    maintainer_email="dev@example.org",
    description="The rig contract in Python: QoS profiles, message codes, message/array converters.",
    license="Apache-2.0",
)
