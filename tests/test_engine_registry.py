"""The engine contract (issue 36, items 1-2): one abstract engine class, one registry.

* Every registered engine builds a :class:`tensegrity_sim.engine.Physics` of its name,
  and an engine that lacks a method of the contract cannot be built.
* A third engine is one module and one registry entry: a fake engine, installed the way
  a package adds one (an entry point of ``tensegrity_sim.engines`` on the path), reaches
  the CLI's ``--physics``, the config checks (its unsupported setting and factor refused)
  and a campaign whose spawned workers build it.
* No engine is named by a literal outside ``tensegrity_sim`` (the registry's package).
* The import graph of src/ has no circle, function-local imports included.
"""
from __future__ import annotations

import ast
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from tensegrity_sim import registry
from tensegrity_sim.config import SIM_SETTINGS, SimConfig, SimConfigError
from tensegrity_sim.engine import Physics
from tensegrity_sim.twin import make_twin

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"

FAKE_SPEC = '''
from tensegrity_sim.registry import EngineSpec

SPEC = EngineSpec("fake", "Fake", "fake_engine:FakePhysics", "time_step",
                  unsupported_settings={"restitution": "a test engine that never bounces"},
                  unsupported_factors=frozenset({"friction"}),
                  summary="PyBullet under another name, counting its builds")
'''
FAKE_ENGINE = '''
import os

from tensegrity_sim.physics import TensegrityPhysics


class FakePhysics(TensegrityPhysics):
    """PyBullet's twin under another name; every build appends this process's id to the
    file $FAKE_ENGINE_BUILDS (its physical effect: the builds a campaign made)."""

    ENGINE = "fake"

    def __init__(self, config=None, **kwargs):
        super().__init__(config, **kwargs)
        with open(os.environ["FAKE_ENGINE_BUILDS"], "a") as f:
            f.write(f"{os.getpid()}\\n")
'''


def _install_fake_engine(where: Path) -> None:
    """A package with an engine, as pip would leave it: its modules and a dist-info with
    the entry point ``fake = fake_engine_spec:SPEC`` in the ``tensegrity_sim.engines`` group."""
    (where / "fake_engine_spec.py").write_text(FAKE_SPEC)
    (where / "fake_engine.py").write_text(FAKE_ENGINE)
    dist = where / "fake_engine-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-engine\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        f"[{registry.ENTRY_POINT_GROUP}]\nfake = fake_engine_spec:SPEC\n")


@pytest.mark.parametrize("name", list(registry.ENGINE_NAMES))
def test_every_registered_engine_builds_a_physics_of_its_name(name):
    with make_twin(SimConfig(physics=name)) as sim:
        assert isinstance(sim, Physics) and sim.ENGINE == name
        assert registry.engine_spec(name).engine_class() is type(sim)
        # its own time step is the one its spec names
        assert sim.config.step_size == getattr(sim.config, registry.time_step_setting(name))


def test_an_engine_without_a_method_of_the_contract_cannot_be_built():
    from tensegrity_sim.physics import TensegrityPhysics

    class NoForces(Physics):  # the contract but for the force queries
        ENGINE = "noforces"
        __init__ = TensegrityPhysics.__init__
        _build, _place = TensegrityPhysics._build, TensegrityPhysics._place
        _snapshot, _stand = TensegrityPhysics._snapshot, TensegrityPhysics._stand
        step, touching_nodes = TensegrityPhysics.step, TensegrityPhysics.touching_nodes
        close, perturb = TensegrityPhysics.close, TensegrityPhysics.perturb

    with pytest.raises(TypeError, match="abstract method.*actuator_forces"):
        NoForces(SimConfig())


def test_an_unknown_engine_is_refused_with_the_registered_ones():
    with pytest.raises(SimConfigError, match="physics.*one of pybullet, mujoco"):
        SimConfig(physics="ode").validated()
    with pytest.raises(registry.EngineRegistryError, match="one of pybullet, mujoco"):
        registry.engine_spec("ode")


def test_a_registered_engine_reaches_the_config_checks_and_the_flags():
    from tensegrity_sim.physics import TensegrityPhysics

    from tensegrity_eval.cli import build_parser

    class Renamed(TensegrityPhysics):
        ENGINE = "renamed"

    spec = registry.EngineSpec("renamed", "Renamed", Renamed, "time_step",
                               unsupported_settings={"restitution": "no bounce here"})
    with registry.registered(spec):
        assert "renamed" in SIM_SETTINGS["physics"].choices
        assert "renamed" in SIM_SETTINGS["physics"].descriptor().additional_constraints
        SimConfig(physics="renamed").validated()
        with pytest.raises(SimConfigError, match=r"restitution 0\.5 is not implemented on the "
                           r"renamed engine \(no bounce here\)"):
            SimConfig(physics="renamed", restitution=0.5).validated()
        args = build_parser().parse_args(["convergence", "--physics", "renamed"])
        assert args.physics == "renamed"
        with make_twin(SimConfig(physics="renamed")) as sim:
            assert type(sim) is Renamed
    assert "renamed" not in registry.ENGINE_NAMES  # removed after the block
    with pytest.raises(SimConfigError, match="physics"):
        SimConfig(physics="renamed").validated()


def test_an_engine_class_of_another_name_is_refused_when_built():
    from tensegrity_sim.engine import PhysicsError
    from tensegrity_sim.physics import TensegrityPhysics

    with registry.registered(registry.EngineSpec("other", "Other", TensegrityPhysics,
                                                 "time_step")):
        with pytest.raises(PhysicsError, match="not a Physics subclass whose ENGINE is 'other'"):
            make_twin(SimConfig(physics="other"))


@pytest.mark.slow
def test_a_third_engine_installed_as_an_entry_point_runs_a_campaign(tmp_path):
    """The fake engine is seen by a fresh process (as a user's shell would): its
    ``--physics`` choice and help, its config checks, and a 6-trial campaign on 2 spawned
    workers, every trial logged as run on it and every worker building it."""
    plugin = tmp_path / "site"
    plugin.mkdir()
    _install_fake_engine(plugin)
    builds = tmp_path / "builds.txt"
    script = textwrap.dedent(f'''
        import os, sys
        from tensegrity_sim.config import SimConfig, SimConfigError
        from tensegrity_sim.registry import ENGINE_NAMES
        from tensegrity_eval.campaigns.campaign import load_outcomes
        from tensegrity_eval.campaigns.config import CampaignConfigError
        from tensegrity_eval.campaigns.loading import load_config
        from tensegrity_eval.cli import build_parser
        from tensegrity_eval.logs.mcaplog import read_trial_metadata, trial_files
        from tensegrity_eval.runtime.executors import run_executor

        assert tuple(ENGINE_NAMES) == ("pybullet", "mujoco", "fake"), tuple(ENGINE_NAMES)
        assert build_parser().parse_args(["campaign", "robustness", "--physics", "fake"]).physics == "fake"
        try:
            SimConfig(physics="fake", restitution=0.5).validated()
            sys.exit("restitution accepted")
        except SimConfigError as e:
            print("refused:", e)
        try:
            load_config("robustness", overrides={{"physics": "fake", "model_form": {{"friction": "default"}}}})
            sys.exit("friction drawn")
        except CampaignConfigError as e:
            print("refused:", e)
        config = load_config("robustness", overrides={{"physics": "fake", "samples": 3,
                                                       "gaits": [1, 10], "workers": 2}})
        out = {str(tmp_path / "campaign")!r}
        run_executor(config, out, "local", progress=False)
        outs = load_outcomes(os.path.join(out, "trials"))
        assert len(outs) == 6 and {{o.extra["physics"] for o in outs}} == {{"fake"}}
        assert {{read_trial_metadata(p)[1]["physics"] for p in trial_files(os.path.join(out, "trials"))}} == {{"fake"}}
        print("outcomes:", sorted(o.record.outcome for o in outs))
    ''')
    env = {**os.environ, "FAKE_ENGINE_BUILDS": str(builds),
           "PYTHONPATH": os.pathsep.join([str(plugin), os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                       env=env, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "refused: restitution 0.5 is not implemented on the fake engine" in r.stdout
    assert "refused: config field 'model_form.friction': is not implemented on the fake engine" \
        in r.stdout
    assert "success" in r.stdout.split("outcomes:")[1]  # a campaign that rolled, not 6 faults
    pids = builds.read_text().split()
    assert len(set(pids)) == 2  # both spawned workers built the fake engine (the driver none)
    # the help of a fresh process lists it (the parser reads the registry when it is built)
    h = subprocess.run([sys.executable, "-m", "tensegrity_eval.cli", "campaign", "--help"],
                       capture_output=True, text=True, env=env, timeout=120)
    assert "fake" in h.stdout.split("--physics")[1].split("--")[0], h.stdout


def _string_constants(tree: ast.AST):
    """Every string constant of a module but its docstrings."""
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                docstrings.add(id(body[0].value))
    for node in ast.walk(tree):
        if (isinstance(node, ast.Constant) and isinstance(node.value, str)
                and id(node) not in docstrings):
            yield node


def test_no_engine_is_named_by_a_literal_outside_tensegrity_sim():
    names = {n.lower() for s in registry.REGISTRY.values() for n in (s.name, s.title)}
    found = []
    for f in sorted(SRC.glob("*/*/**/*.py")):
        if "tensegrity_sim" in f.relative_to(SRC).parts[:1] or "build" in f.parts:
            continue
        for node in _string_constants(ast.parse(f.read_text(), str(f))):
            if node.value.strip().lower() in names:
                found.append(f"{f.relative_to(ROOT)}:{node.lineno}: {node.value!r}")
    assert not found, "engine names as literals (read them from tensegrity_sim.registry):\n" \
        + "\n".join(found)


def import_graph() -> dict[str, set[str]]:
    """module -> the modules of src/ it imports, at the top or inside a function (not
    under ``if TYPE_CHECKING``: those never run)."""
    files: dict[str, Path] = {}
    for init in SRC.glob("*/*/__init__.py"):
        pkg = init.parent
        for f in pkg.rglob("*.py"):
            parts = list(f.relative_to(pkg.parent).with_suffix("").parts)
            files[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    graph: dict[str, set[str]] = {m: set() for m in files}

    def known(name: str) -> str | None:
        parts = name.split(".")
        while parts and ".".join(parts) not in files:
            parts.pop()
        return ".".join(parts) or None

    for mod, f in files.items():
        tree = ast.parse(f.read_text(), str(f))
        skip = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                and "TYPE_CHECKING" in ast.unparse(node.test) for n in ast.walk(node)}
        package = mod.split(".") if f.name == "__init__.py" else mod.split(".")[:-1]
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(package[:len(package) - node.level + 1] + ([base] if base else []))
                targets = [base] + [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            for t in targets:
                m = known(t)
                if m and m != mod:
                    graph[mod].add(m)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_import_graph_finder_sees_a_planted_circle(tmp_path):
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_the_import_graph_of_src_has_no_circle_lazy_imports_included():
    graph = import_graph()
    assert len(graph) > 90 and "tensegrity_sim.registry" in graph["tensegrity_sim.config"]
    assert cycles(graph) == []
