"""The code's shape (issue 36, item 4), read from the source with ``ast``:

* no module of tensegrity_eval over 600 lines, no function over 80;
* a function-local import only where the import is heavy or optional, for the reason
  :data:`LAZY` gives its package -- or in a command module (``tensegrity_eval/cli``),
  whose library is imported when the command runs: ``tensegrity-eval --help`` imports
  every command module, and a node's ``--help`` never starts one.
"""
from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"

#: Why a package is imported inside the function that needs it (one reason per package).
LAZY = {
    **{p: "ROS 2: only what talks to a ROS graph imports it, so the in-process executors, "
          "the offline tools and their tests run without one"
       for p in ("rclpy", "rcl_interfaces", "std_msgs", "std_srvs", "sensor_msgs", "geometry_msgs",
                 "diagnostic_msgs", "lifecycle_msgs", "visualization_msgs", "ament_index_python")},
    "matplotlib": "a figure: imported where one is drawn (its import costs about 0.5 s)",
    "SALib": "Sobol' indices: only the studies that compute them",
    "distributed": "the Dask executor: an optional extra (requirements' dask), imported "
                   "only when a Dask pool starts",
    "rosbags": "the CDR encoder of a log: imported on the first message a log writes",
    "ctypes": "Linux prctl: a worker's parent-death signal, set in the worker only",
}


def _modules() -> dict[str, Path]:
    out = {}
    for init in SRC.glob("*/*/__init__.py"):
        pkg = init.parent
        for f in pkg.rglob("*.py"):
            parts = list(f.relative_to(pkg.parent).with_suffix("").parts)
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def _targets(mod: str, node: ast.Import | ast.ImportFrom, f: Path) -> list[str]:
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    base = node.module or ""
    if node.level:
        package = mod.split(".") if f.name == "__init__.py" else mod.split(".")[:-1]
        base = ".".join(package[:len(package) - node.level + 1] + ([base] if base else []))
    return [base]


def _lazy_packages(modules: dict[str, Path]) -> dict[str, str]:
    """Module of src/ -> the LAZY package it imports at its top, directly or through
    another module of src/ (so importing it is as heavy as that package)."""
    top: dict[str, set[str]] = {}
    direct: dict[str, str] = {}
    for mod, f in modules.items():
        top[mod] = set()
        for n in ast.parse(f.read_text()).body:
            for x in ([n] if isinstance(n, (ast.Import, ast.ImportFrom)) else []):
                for t in _targets(mod, x, f):
                    if t.split(".")[0] in LAZY:
                        direct.setdefault(mod, t.split(".")[0])
                    parts = t.split(".")
                    while parts and ".".join(parts) not in modules:
                        parts.pop()
                    if parts and ".".join(parts) != mod:
                        top[mod].add(".".join(parts))
    out: dict[str, str] = {}

    def heavy(m: str, seen: frozenset = frozenset()) -> str | None:
        if m in out:
            return out[m]
        if m in direct:
            out[m] = direct[m]
            return out[m]
        for d in top[m] - seen:
            h = heavy(d, seen | {m})
            if h:
                out[m] = h
                return h
        return None

    for m in modules:
        heavy(m)
    return out


def test_no_module_of_tensegrity_eval_is_over_600_lines_and_no_function_over_80():
    long_modules, long_functions = [], []
    for f in sorted((SRC / "tensegrity_eval" / "tensegrity_eval").rglob("*.py")):
        text = f.read_text()
        if text.count("\n") > 600:
            long_modules.append(f"{f.relative_to(SRC)}: {text.count(chr(10))} lines")
        for n in ast.walk(ast.parse(text)):
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = n.end_lineno - n.lineno + 1
                if length > 80:
                    long_functions.append(f"{f.relative_to(SRC)}:{n.lineno} {n.name}: {length}")
    assert not long_modules and not long_functions, long_modules + long_functions


def test_a_function_local_import_is_of_a_heavy_or_optional_package_or_in_a_command():
    modules = _modules()
    heavy = _lazy_packages(modules)
    needless = []
    for mod, f in sorted(modules.items()):
        if ".cli." in f"{mod}.":
            continue
        tree = ast.parse(f.read_text())
        parents = {c: p for p in ast.walk(tree) for c in ast.iter_child_nodes(p)}
        for n in ast.walk(tree):
            if not isinstance(n, (ast.Import, ast.ImportFrom)):
                continue
            p, in_function = parents.get(n), False
            while p is not None:
                in_function |= isinstance(p, (ast.FunctionDef, ast.AsyncFunctionDef))
                p = parents.get(p)
            if not in_function:
                continue
            for t in _targets(mod, n, f):
                parts = t.split(".")
                while parts and ".".join(parts) not in modules:
                    parts.pop()
                internal = ".".join(parts)
                if t.split(".")[0] not in LAZY and not (internal and internal in heavy):
                    needless.append(f"{f.relative_to(SRC)}:{n.lineno}: {ast.unparse(n)}")
    assert not needless, ("import these at the top of their module (or give their package "
                          "a reason in LAZY):\n" + "\n".join(needless))


def test_the_lazy_package_finder_sees_a_heavy_package_through_a_module():
    heavy = _lazy_packages(_modules())
    assert heavy["tensegrity_eval.runtime.graph"] == "rclpy"
    assert heavy.get("tensegrity_eval.runtime.pool") is None  # no ROS in the pool
    assert heavy.get("tensegrity_sim.registry") is None


def test_a_one_letter_module_alias_means_one_module_everywhere():
    meanings: dict[str, set[str]] = {}
    for f in sorted([*SRC.glob("*/*/**/*.py"), *SRC.parent.joinpath("tests").glob("*.py")]):
        if "build" in f.parts:
            continue
        for n in ast.walk(ast.parse(f.read_text())):
            if isinstance(n, (ast.Import, ast.ImportFrom)):
                for a in n.names:
                    if a.asname and len(a.asname) == 1:
                        where = (f"{n.module}.{a.name}" if isinstance(n, ast.ImportFrom)
                                 and n.module else a.name)
                        meanings.setdefault(a.asname, set()).add(where.split(".")[-1])
    assert {k: v for k, v in meanings.items() if len(v) > 1} == {}
    assert meanings.get("P", {"parameters"}) == {"parameters"}
