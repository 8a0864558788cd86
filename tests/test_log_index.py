"""The validation index of a folder of trial logs (tensegrity_eval.logs.index): a log
validated before and unchanged since is not read again, and every change of a log --
or of the index -- sends it back to a full validation."""
from __future__ import annotations

import json
import os
import struct
from pathlib import Path

import pytest

from tensegrity_msgs_py.records import TrialRecord

from tensegrity_eval.campaigns.campaign import load_outcomes
from tensegrity_eval.logs import mcaplog
from tensegrity_eval.logs.errors import LogError
from tensegrity_eval.logs.index import INDEX_NAME, ValidatedLogs
from tensegrity_eval.logs.mcaplog import TrialLog


def _write_trials(trials: Path, n: int = 3) -> list[str]:
    """``n`` committed trial logs with a few messages each; their ids."""
    trials.mkdir(parents=True, exist_ok=True)
    ids = []
    for k in range(n):
        tid = f"g10-s{k:03d}"
        rec = TrialRecord("robustness", tid, 10, "TO-11", "TC-6", "TC-6",
                          {"tendon_stiffness": 30.0 + k, "slope": 0.01 * k, "actuation_factor": 1.0},
                          7, "success" if k % 2 else "failure", travel=0.1 * k, duration=2.0,
                          sim_duration=10.0)
        with TrialLog(trials / f"{tid}.mcap") as log:
            for i in range(300):
                log.write("/clock", "rosgraph_msgs/msg/Clock", mcaplog.topic_qos("clock"),
                          struct.pack("<4sII", b"\0\1\0\0", i, 7 * i), i * 10_000_000)
            log.commit(rec, {"engine": "local", "physics": "pybullet"})
        ids.append(tid)
    return ids


class _Counting:
    """Counts the full validations (the mcap read of a whole log) made through it."""

    def __init__(self, monkeypatch):
        self.n = 0
        real = mcaplog.validated_metadata

        def counted(path):
            self.n += 1
            return real(path)

        import tensegrity_eval.logs.index as index_module

        monkeypatch.setattr(index_module, "validated_metadata", counted)


def test_a_second_read_of_an_unchanged_folder_validates_no_log_and_gives_the_same_trials(
        tmp_path, monkeypatch):
    trials = tmp_path / "trials"
    _write_trials(trials)
    counter = _Counting(monkeypatch)
    first = load_outcomes(trials)
    assert counter.n == 3 and (trials / INDEX_NAME).is_file()
    again = load_outcomes(trials)
    assert counter.n == 3  # nothing read again
    assert [(o.record, o.extra, o.path) for o in again] == \
        [(o.record, o.extra, o.path) for o in first]
    # in the files' order too (a record's parameters, its extra metadata)
    assert [(list(o.record.parameters), list(o.extra)) for o in again] == \
        [(list(o.record.parameters), list(o.extra)) for o in first]
    assert list(again[0].record.parameters) == ["tendon_stiffness", "slope", "actuation_factor"]
    # and what it gives is what the files give, read without the index
    assert [o.record for o in again] == \
        [mcaplog.validate_trial_file(o.path)[0] for o in first]


def test_a_log_changed_after_it_was_indexed_is_validated_again_and_its_damage_found(
        tmp_path, monkeypatch):
    """A byte flipped inside a chunk, the file's size kept: its identity (change time)
    moved, so the log is read in full, the CRC fails and it is quarantined."""
    trials = tmp_path / "trials"
    _write_trials(trials)
    load_outcomes(trials)
    victim = trials / "g10-s001.mcap"
    data = bytearray(victim.read_bytes())
    data[200] ^= 0x01  # inside the first chunk (the header and schemas take < 200 bytes)
    st = victim.stat()
    victim.write_bytes(bytes(data))
    os.utime(victim, ns=(st.st_atime_ns, st.st_mtime_ns))  # its modification time put back
    counter = _Counting(monkeypatch)
    bad: list = []
    out = load_outcomes(trials, bad)
    assert counter.n == 1
    assert [o.record.trial_id for o in out] == ["g10-s000", "g10-s002"]
    assert [p.name for p, _ in bad] == ["g10-s001.mcap"]
    assert "g10-s001.mcap" not in json.loads((trials / INDEX_NAME).read_text())["logs"]


def test_an_index_entry_edited_by_hand_is_not_believed(tmp_path, monkeypatch):
    """An entry whose record was edited (another outcome) fails the record's digest: the
    log is validated from the file, which says what the trial was."""
    trials = tmp_path / "trials"
    _write_trials(trials)
    load_outcomes(trials)
    path = trials / INDEX_NAME
    doc = json.loads(path.read_text())
    doc["logs"]["g10-s000.mcap"]["meta"]["outcome"] = "success"
    path.write_text(json.dumps(doc))
    counter = _Counting(monkeypatch)
    out = load_outcomes(trials)
    assert counter.n == 1
    assert out[0].record.outcome == "failure"


@pytest.mark.parametrize("index_text", ["", "{not json", json.dumps({"version": 0, "logs": {}})])
def test_a_missing_damaged_or_older_index_only_costs_a_full_validation(tmp_path, monkeypatch,
                                                                        index_text):
    trials = tmp_path / "trials"
    _write_trials(trials)
    if index_text:
        (trials / INDEX_NAME).write_text(index_text)
    counter = _Counting(monkeypatch)
    assert len(load_outcomes(trials)) == 3
    assert counter.n == 3
    assert json.loads((trials / INDEX_NAME).read_text())["version"] == 1


def test_an_index_that_cannot_be_written_is_left_unwritten_and_says_why(tmp_path):
    """The index's place is taken by a folder (as a read-only folder would refuse it, for
    any user, root included): the write fails, the read does not."""
    trials = tmp_path / "trials"
    _write_trials(trials, 1)
    (trials / INDEX_NAME).mkdir()
    with ValidatedLogs(trials) as index:
        index.validate(trials / "g10-s000.mcap")
    assert "Is a directory" in index.unwritable
    assert not list(trials.glob(f"{INDEX_NAME}.*.tmp"))


def test_a_log_removed_since_leaves_the_index_and_a_renamed_copy_is_refused(tmp_path):
    trials = tmp_path / "trials"
    _write_trials(trials)
    load_outcomes(trials)
    (trials / "g10-s002.mcap").unlink()
    os.replace(trials / "g10-s001.mcap", trials / "g10-s009.mcap")
    with ValidatedLogs(trials) as index:
        assert index.validate(trials / "g10-s000.mcap")[0].trial_id == "g10-s000"
        with pytest.raises(LogError, match="holds trial 'g10-s001', not 'g10-s009'"):
            index.validate(trials / "g10-s009.mcap")
    assert sorted(json.loads((trials / INDEX_NAME).read_text())["logs"]) == ["g10-s000.mcap"]
