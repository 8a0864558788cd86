"""Reproducible campaigns: the same config and seed give the same trials, bit for bit,
through the ROS graph (lock-step) on 1 or 2 workers, twice, in-process on local worker
processes and on a Dask LocalCluster -- and the same trial logs."""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from conftest import run_small_campaign
from tensegrity_eval.logs.mcaplog import read_trial_record, trial_files

pytestmark = [pytest.mark.ros, pytest.mark.slow]

@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("determinism")
    return {key: run_small_campaign(base / "-".join(map(str, key)), *key)
            for key in (("graph", 2), ("graph", 1), ("local", 1), ("dask", 2))}


def _trials(out: Path) -> dict[str, tuple]:
    """trial id -> (outcome, final face, travel, sim time) of every logged trial."""
    out_ = {}
    for p in trial_files(out / "trials"):
        r = read_trial_record(p)
        out_[r.trial_id] = (r.outcome, r.final_face,
                            "nan" if math.isnan(r.travel) else r.travel, r.sim_duration)
    return out_


def test_the_results_table_is_bit_identical_on_every_engine_and_worker_count(runs):
    tables = {k: (out / "results.csv").read_bytes() for k, out in runs.items()}
    assert len(set(tables.values())) == 1, tables


def test_every_trial_ends_the_same_on_every_engine(runs):
    ref = _trials(runs[("graph", 2)])
    assert len(ref) == 6 and {v[0] for v in ref.values()} >= {"success", "infeasible"}
    for key, out in runs.items():
        assert _trials(out) == ref, key


def test_a_second_graph_run_repeats_the_first(tmp_path, runs):
    again = run_small_campaign(tmp_path / "again", "graph", 2)
    assert (again / "results.csv").read_bytes() == (runs[("graph", 2)] / "results.csv").read_bytes()
    assert _trials(again) == _trials(runs[("graph", 2)])


def _sim_origin(path: Path, first_log_ns: int) -> int:
    """The sim time of the log's first log time: log times are the trial's wall start
    plus the sim offset (the rosbag2 record's custom_data); older logs: sim time."""
    import yaml
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        for m in make_reader(fh).iter_metadata():
            if m.name == "rosbag2":
                c = yaml.safe_load(m.metadata["serialized_metadata"])["custom_data"]
                return int(c["sim_start_ns"]) + first_log_ns - int(c["wall_start_ns"])
    return first_log_ns


def _messages(path: Path) -> list[tuple]:
    """Every logged message but /diagnostics (it carries wall-clock rates), decoded by an
    independent reader (rosbags), with times relative to the log's first message (log
    times and header stamps alike)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    def plain(x, t0):
        if getattr(x, "__msgtype__", "") == "builtin_interfaces/msg/Time":
            v = x.sec * 10**9 + x.nanosec
            return ("time", v - t0 if v else None)  # 0 = unset, not a time
        if hasattr(x, "__dataclass_fields__"):
            return {k: plain(getattr(x, k), t0) for k in x.__dataclass_fields__}
        if isinstance(x, (list, tuple)):
            return [plain(v, t0) for v in x]
        return x.tolist() if hasattr(x, "tolist") else x

    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        conns = [c for c in r.connections if not c.topic.endswith("/diagnostics")]
        raw = [(ts, c.topic.rsplit("/", 1)[-1], r.deserialize(d, c.msgtype))
               for c, ts, d in r.messages(connections=conns)]
    t0 = min(ts for ts, _, _ in raw)
    s0 = _sim_origin(path, t0)
    return sorted((ts - t0, topic, repr(plain(m, s0))) for ts, topic, m in raw)


def test_an_in_process_trial_logs_the_messages_a_graph_trial_logs(runs):
    graph, local = runs[("graph", 2)] / "trials", runs[("local", 1)] / "trials"
    names = sorted(p.name for p in trial_files(graph))
    assert names == sorted(p.name for p in trial_files(local))
    for name in names:
        a, b = _messages(graph / name), _messages(local / name)
        assert len(a) > 2 and a == b, name
        assert {t for _, t, _ in a} <= {"actuator_state", "robot_state", "markers",
                                        "actuator_command", "robot_nodes", "robot_centroid",
                                        "robot_face", "tf"}
