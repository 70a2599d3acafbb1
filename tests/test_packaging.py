"""Every import a package makes is declared in its package.xml with a valid rosdep key, and every
declared dependency is used: ``rosdep install`` alone must give a working workspace."""
from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from conftest import REPO

SRC = REPO / "ros2_ws" / "src"
#: Python modules -> their rosdep keys (checked in ros/rosdistro's rosdep/python.yaml:
#: python3-numpy, python3-scipy, python3-matplotlib, python3-yaml are system keys;
#: mcap-ros2-support is a pip key whose package depends on mcap, which depends on zstandard)
PYTHON_KEYS = {"numpy": "python3-numpy", "scipy": "python3-scipy", "matplotlib": "python3-matplotlib",
               "mcap": "mcap-ros2-support", "mcap_ros2": "mcap-ros2-support", "zstandard": "mcap-ros2-support",
               "yaml": "python3-yaml"}
#: ROS 2 Jazzy packages we use (all in ros/rosdistro jazzy/distribution.yaml) and our own
ROS_PACKAGES = {"rclpy", "rcl_interfaces", "builtin_interfaces", "std_msgs", "std_srvs", "diagnostic_msgs",
                "ament_index_python", "rosidl_default_runtime", "rig_msgs", "rig_contract", "rig_sim",
                "ilc_drivefile"}
VALID_KEYS = set(PYTHON_KEYS.values()) | ROS_PACKAGES | {"python3-pytest", "python3-hypothesis"}
PYTHON_PACKAGES = sorted(p.parent.name for p in SRC.glob("*/setup.py"))


def imported_modules(package_dir: Path) -> set[str]:
    """Top-level names of every absolute import in the package's modules."""
    names: set[str] = set()
    for f in package_dir.rglob("*.py"):
        if f.name == "setup.py" or "test" in f.parts:
            continue
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names


def declared(package_xml: Path) -> dict[str, set[str]]:
    root = ET.parse(package_xml).getroot()
    out: dict[str, set[str]] = {}
    for tag in ("depend", "exec_depend", "build_depend", "test_depend", "buildtool_depend"):
        out[tag] = {e.text.strip() for e in root.findall(tag) if e.text}
    return out


@pytest.mark.parametrize("pkg", PYTHON_PACKAGES)
def test_every_import_is_declared_and_every_run_dependency_is_used(pkg):
    pkg_dir = SRC / pkg
    deps = declared(pkg_dir / "package.xml")
    run = deps["depend"] | deps["exec_depend"]
    stdlib = set(sys.stdlib_module_names) | {"setuptools"}
    needed = set()
    for mod in imported_modules(pkg_dir / pkg) - stdlib - {pkg}:
        key = PYTHON_KEYS.get(mod, mod)
        assert key in VALID_KEYS, f"{pkg} imports {mod!r}, which has no known rosdep key"
        needed.add(key)
    missing = needed - run
    assert not missing, f"{pkg}/package.xml does not declare {sorted(missing)}"
    unused = run - needed - {"rosidl_default_runtime"}
    assert not unused, f"{pkg}/package.xml declares {sorted(unused)} but no module imports them"
    assert (run | deps["test_depend"]) <= VALID_KEYS


def test_the_interfaces_package_declares_its_generators():
    deps = declared(SRC / "rig_msgs" / "package.xml")
    assert {"ament_cmake", "rosidl_default_generators"} <= deps["buildtool_depend"]
    assert "rosidl_default_runtime" in deps["exec_depend"]


def test_license_file_is_the_apache_2_0_text_every_package_declares():
    """LICENSE holds the Apache License 2.0 (its title, its 9 sections, the end of its terms) and every
    package.xml and setup.py names Apache-2.0."""
    text = (REPO / "LICENSE").read_text(encoding="utf-8")
    assert "Apache License" in text and "Version 2.0, January 2004" in text
    for n, section in enumerate(("Definitions", "Grant of Copyright License", "Grant of Patent License",
                                 "Redistribution", "Submission of Contributions", "Trademarks",
                                 "Disclaimer of Warranty", "Limitation of Liability",
                                 "Accepting Warranty or Additional Liability"), start=1):
        assert f"{n}. {section}." in text, section
    assert "END OF TERMS AND CONDITIONS" in text
    for xml in sorted(SRC.glob("*/package.xml")):
        licenses = [e.text.strip() for e in ET.parse(xml).getroot().findall("license")]
        assert licenses == ["Apache-2.0"], xml
    for setup in sorted(SRC.glob("*/setup.py")):
        assert 'license="Apache-2.0"' in setup.read_text(encoding="utf-8"), setup
