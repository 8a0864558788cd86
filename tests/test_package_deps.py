"""Each package.xml declares every runtime dependency its code imports, so `rosdep
install --from-paths src` on a ROS install brings them: an ``exec_depend`` with the
rosdep key (ROS packages by name; Python libraries by their rosdistro key), or, where
rosdistro has no key, a "pip only" comment naming it (installed from constraints.txt).

The keys used were checked against rosdistro's rosdep/python.yaml and
jazzy/distribution.yaml (python3-pybullet-pip, python3-rosbags-pip, launch, launch_ros,
mcap-ros2-support exist; mcap, SALib, distributed have none).
"""
from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("tensegrity_msgs_py", "tensegrity_sim", "tensegrity_hw", "tensegrity_eval")

#: import name -> rosdep key, for Python libraries (ROS packages' key is their name).
PYTHON_KEYS = {"numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml",
               "matplotlib": "python3-matplotlib", "mpl_toolkits": "python3-matplotlib",
               "tqdm": "python3-tqdm", "serial": "python3-serial",
               "pybullet": "python3-pybullet-pip", "rosbags": "python3-rosbags-pip"}
#: build-time only (setup.py)
BUILD_ONLY = {"setuptools"}


def _imports(pkg: str) -> set[str]:
    found: set[str] = set()
    base = ROOT / "src" / pkg
    files = [*(base / pkg).rglob("*.py"), *(base / "launch").glob("*.py")]
    for f in files:
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.Import):
                found |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
    own = {pkg, "__future__"}
    return {m for m in found if m not in sys.stdlib_module_names and m not in own
            and m not in BUILD_ONLY}


def _declared(pkg: str) -> tuple[set[str], set[str]]:
    text = (ROOT / "src" / pkg / "package.xml").read_text()
    root = ET.fromstring(text)
    keys = {e.text.strip() for e in root.iter() if e.tag in ("exec_depend", "depend")}
    pip_only: set[str] = set()
    for m in re.finditer(r"<!--\s*pip only[^:]*:\s*([^\n]*)", text):
        pip_only |= set(m.group(1).split())
    return keys, pip_only


@pytest.mark.parametrize("pkg", PACKAGES)
def test_every_imported_runtime_dependency_is_an_exec_depend_or_a_named_pip_install(pkg):
    keys, pip_only = _declared(pkg)
    missing = []
    for mod in sorted(_imports(pkg)):
        key = PYTHON_KEYS.get(mod, mod)
        if key not in keys and mod not in pip_only:
            missing.append(f"{mod} (key {key})")
    assert not missing, f"{pkg}/package.xml declares no dependency on: {', '.join(missing)}"


def test_the_check_sees_an_undeclared_import():
    """The control: tensegrity_eval imports mcap, declared only as a pip install."""
    keys, pip_only = _declared("tensegrity_eval")
    assert "mcap" in _imports("tensegrity_eval")
    assert "mcap" not in keys and "mcap" in pip_only
    assert "launch" in _imports("tensegrity_sim") and "launch" in _declared("tensegrity_sim")[0]


def test_every_pip_only_dependency_is_pinned_in_the_constraints():
    pins = {line.split("==")[0].strip().lower()
            for line in (ROOT / "constraints.txt").read_text().splitlines() if "==" in line}
    for pkg in PACKAGES:
        for name in _declared(pkg)[1]:
            assert name.lower() in pins, f"{name} (pip only in {pkg}) is not in constraints.txt"


def test_colcon_test_runs_every_test_file_of_the_suite_in_exactly_one_package():
    """`colcon test` runs pytest in each package's directory, on the test files its
    setup.cfg names (and only for a package whose setup.py declares pytest)."""
    import configparser

    owners: dict[str, list[str]] = {}
    for pkg in PACKAGES:
        base = ROOT / "src" / pkg
        cfg = configparser.ConfigParser(interpolation=None)
        cfg.read(base / "setup.cfg")
        for entry in cfg["tool:pytest"]["testpaths"].split():
            path = (base / entry).resolve()
            assert path.is_file() and path.parent == ROOT / "tests", (pkg, entry)
            owners.setdefault(path.name, []).append(pkg)
        setup = ast.parse((base / "setup.py").read_text())
        kw = {k.arg: k.value for n in ast.walk(setup) if isinstance(n, ast.Call)
              for k in n.keywords}
        assert "pytest" in ast.literal_eval(kw["tests_require"]), pkg
    files = sorted(p.name for p in (ROOT / "tests").glob("test_*.py"))
    assert {f: owners.get(f, []) for f in files if len(owners.get(f, [])) != 1} == {}
    assert sorted(owners) == files
