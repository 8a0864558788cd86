"""One trial function, one executor setting, one runtime (issue 22 items 2-3).

The gait search's probes, the transition model's responses and the convergence study's
trials run with the executor settings of the campaign they serve: at those settings a
trial of theirs ends exactly where the campaign's own trial of the same gait and sample
ends; at another poll it does not (the executor sends the return command at another
time). The local and Dask engines import no rclpy, and the package has no import circle.
"""
from __future__ import annotations

import ast
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from tensegrity_eval.analysis import convergence
from tensegrity_eval.runtime import pool as runtime
from tensegrity_eval.search import settings as search_settings
from tensegrity_eval.trial import probe
from tensegrity_eval.trial.backend import TwinBackend
from tensegrity_eval.campaigns.loading import gait_executor_settings, load_config
from tensegrity_eval.campaigns.analyses import plan
from tensegrity_eval.campaigns.campaign import run_campaign_trial
from tensegrity_eval.trial.executor import ExecutorSettings
from tensegrity_eval.planning.measure import response_trial

PKG = Path(__file__).resolve().parents[1] / "src" / "tensegrity_eval" / "tensegrity_eval"
#: Not the campaign's poll (0.2 s): the search's and the model's before issue 22.
OTHER = ExecutorSettings(poll=0.02)


@pytest.fixture(scope="module")
def campaign_trial():
    """Gait 1 on the robustness campaign's first sample, as the campaign runs it: (its
    spec, its record)."""
    cfg = load_config("robustness", overrides={"samples": 1, "gaits": [1], "workers": 1})
    spec = plan(cfg)[0]
    from tensegrity_sim.config import SimConfig
    from tensegrity_sim.twin import make_twin

    # a twin of its own: the process's twin may carry fields other tests configured
    with make_twin(SimConfig()) as ph, tempfile.TemporaryDirectory() as d:
        o = run_campaign_trial(spec, TwinBackend(ph), cfg, Path(d), executor="local")
    return spec, o.record


def _travels(spec, executor: ExecutorSettings) -> dict[str, float]:
    """The ground travel [m] of the same trial run as a search probe, a transition-model
    response and a convergence trial, each with ``executor`` in its trial context."""
    task = (spec.gait.delta, spec.gait.start_face, spec.gait.expected_face, spec.parameters)
    p = runtime.in_context("pybullet", executor, probe.probe_trial, task)
    r = runtime.in_context("pybullet", executor, response_trial, (spec.gait, 0.0, spec.parameters))
    c = runtime.in_context("pybullet", executor, convergence.convergence_trial,
                           (0.004, spec.gait, 0, spec.parameters, "pybullet"))
    return {"probe": math.hypot(p.dx, p.dy), "response": math.hypot(r[2], r[3]),
            "convergence": c.travel}


def test_search_model_and_convergence_trials_at_the_campaigns_settings_end_where_its_own_does(
        campaign_trial):
    spec, record = campaign_trial
    travels = _travels(spec, gait_executor_settings())
    # the probe looks at its margin every MARGIN_LOOK s and still takes the same steps
    assert travels["probe"] == travels["convergence"] == record.travel
    assert travels["response"] == pytest.approx(record.travel, abs=1e-12)  # rotated frame


def test_at_another_poll_the_same_trials_end_elsewhere(campaign_trial):
    spec, record = campaign_trial
    travels = _travels(spec, OTHER)
    assert all(abs(t - record.travel) > 1e-7 for t in travels.values()), travels


def test_the_search_and_the_studies_take_their_settings_from_the_campaign_config():
    shipped = load_config("robustness").executor
    assert gait_executor_settings() == shipped == ExecutorSettings(poll=0.2, settle_timeout=15.0)
    assert search_settings.SearchSettings().executor == shipped
    custom = load_config("robustness", overrides={"poll": 0.05, "settle_timeout": 9.0})
    assert custom.executor == ExecutorSettings(poll=0.05, settle_timeout=9.0)


def test_the_convergence_study_runs_with_its_campaign_configs_executor(campaign_trial):
    spec, record = campaign_trial
    cfg = load_config("robustness", overrides={"samples": 1, "gaits": [1], "poll": OTHER.poll})
    (point,) = convergence.run(cfg, [0.004], workers=1)
    assert point.travel == _travels(spec, OTHER)["convergence"] != record.travel


def test_executor_settings_refuse_a_poll_or_timeout_that_is_not_a_positive_time():
    for bad in ({"poll": 0.0}, {"poll": math.nan}, {"settle_timeout": -1.0}):
        with pytest.raises(ValueError, match="must be a positive time"):
            ExecutorSettings(**bad)


def _imports(path: Path) -> set[str]:
    """The sibling modules ``path`` imports at module level (``from .x import ...``)."""
    out = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module:
                out.add(node.module.split(".")[0])
            else:
                out.update(a.name for a in node.names)
    return out


def test_the_evaluation_package_has_no_import_circle_at_module_level():
    graph = {p.stem: _imports(p) for p in PKG.glob("*.py")}
    state: dict[str, int] = {}

    def visit(m: str, trail: list[str]) -> None:
        if state.get(m) == 1:
            pytest.fail("import circle: " + " -> ".join(trail[trail.index(m):] + [m]))
        if state.get(m) == 2 or m not in graph:
            return
        state[m] = 1
        for n in sorted(graph[m]):
            visit(n, trail + [m])
        state[m] = 2

    for m in sorted(graph):
        visit(m, [])


@pytest.mark.slow
def test_a_local_campaign_runs_without_importing_rclpy(tmp_path):
    script = (
        "import sys\n"
        "from tensegrity_eval.campaigns.loading import load_config\n"
        "from tensegrity_eval.runtime.executors import run_executor\n"
        "if __name__ == '__main__':\n"
        "    cfg = load_config('robustness', overrides={'samples': 1, 'gaits': [1], 'workers': 1})\n"
        f"    outs, _ = run_executor(cfg, {str(tmp_path / 'out')!r}, 'local', progress=False)\n"
        "    print(len(outs), 'rclpy' in sys.modules)\n")
    (tmp_path / "run.py").write_text(script)
    r = subprocess.run([sys.executable, str(tmp_path / "run.py")], capture_output=True,
                       text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split() == ["1", "False"]
