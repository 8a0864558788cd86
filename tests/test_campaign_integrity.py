"""Campaigns never lose a trial without saying so, and logs are checked, not trusted.

In-process (the twin as a backend, no ROS graph): the runner's accounting, the log
validation and quarantine, the out-dir lock and output errors.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from tensegrity_eval.trial.backend import BackendError, Diverged, LinkLost, TwinBackend
from tensegrity_eval.campaigns.campaign import TAINTED_DIR, load_outcomes
from tensegrity_eval.campaigns.config import CampaignError
from tensegrity_eval.campaigns.loading import load_config
from tensegrity_eval.runtime.runner import CampaignRunner, out_dir_lock
from tensegrity_eval.logs.errors import LogError
from tensegrity_eval.logs.mcaplog import trial_files, validate_trial_file
from tensegrity_sim.config import SimConfig
from tensegrity_sim.physics import TensegrityPhysics

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def twin():
    with TensegrityPhysics(SimConfig()) as ph:
        yield ph


def _config(samples=2, gaits=(10,)):
    return load_config("robustness", overrides={"samples": samples, "gaits": list(gaits),
                                                "workers": 1})


class _Dying(TwinBackend):
    """The twin, whose link drops on the first ``drops`` resets; with ``restartable`` it
    behaves like a worker the campaign started (it can be restarted)."""

    def __init__(self, physics, drops: int, restartable: bool):
        super().__init__(physics)
        self.drops, self.restarted = drops, 0
        if restartable:
            self.worker = object()

    def reset(self) -> str:
        if self.drops > 0:
            self.drops -= 1
            raise LinkLost("worker process exited with code -9")
        return super().reset()

    def recover(self) -> None:
        self.restarted += 1


@pytest.fixture(scope="module")
def finished(tmp_path_factory, twin):
    """A finished two-trial campaign directory."""
    out = tmp_path_factory.mktemp("finished")
    runner = CampaignRunner(_config(), out, [TwinBackend(twin)], progress=False)
    runner.run()
    return out


def test_a_complete_campaign_accounts_for_every_planned_trial(finished, twin):
    runner = CampaignRunner(_config(), finished, [TwinBackend(twin)], progress=False)
    runner.run()  # resumes: nothing left to run
    s = runner.summary
    assert s.planned == ["g10-s000", "g10-s001"] and sorted(s.logged) == s.planned
    assert s.complete and not s.missing and s.aborted == [] and s.counted + s.infeasible == 2
    assert "2 planned, 2 logged" in s.text()


def test_a_dead_worker_is_restarted_and_its_trial_runs_again(tmp_path, twin):
    backend = _Dying(twin, drops=1, restartable=True)
    runner = CampaignRunner(_config(), tmp_path, [backend], progress=False)
    runner.run()
    s = runner.summary
    assert backend.restarted == 1 and s.restarts == 1
    assert [a[0] for a in s.aborted] == ["g10-s000"] and s.complete
    assert "exited with code -9" in s.aborted[0][1]  # the reason is kept
    assert sorted(p.stem for p in trial_files(tmp_path / "trials")) == s.planned


def test_a_trial_lost_on_a_robot_that_cannot_be_restarted_is_reported_missing(tmp_path, twin):
    runner = CampaignRunner(_config(), tmp_path, [_Dying(twin, drops=1, restartable=False)],
                            progress=False)
    runner.run()
    s = runner.summary
    assert not s.complete and s.missing == ["g10-s000"]
    text = s.text()
    assert "INCOMPLETE: 1 planned trial(s) did not run: g10-s000" in text
    assert "run the same command again to resume" in text


def test_a_trial_that_keeps_aborting_is_given_up_after_three_attempts(tmp_path, twin):
    backend = _Dying(twin, drops=10, restartable=True)
    runner = CampaignRunner(_config(samples=1), tmp_path, [backend], progress=False)
    runner.run()
    assert [a[0] for a in runner.summary.aborted] == ["g10-s000"] * 3
    assert runner.summary.missing == ["g10-s000"]


def _copy_trials(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src / "trials", dst / "trials")
    return dst / "trials"


def _first_chunk_middle(data: bytes) -> int:
    """Offset of a byte in the middle of the first Chunk record's compressed records
    (MCAP: 8-byte magic, then records of opcode u8, length u64, content)."""
    import struct

    pos = 8
    while pos < len(data):
        op, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        if op == 0x06:  # Chunk: start u64, end u64, size u64, crc u32, compression str,
            body = pos + 9  # records length u64, records
            clen = struct.unpack_from("<I", data, body + 28)[0]
            records = body + 32 + clen + 8
            rlen = struct.unpack_from("<Q", data, records - 8)[0]
            return records + rlen // 2
        pos += 9 + length
    raise AssertionError("no chunk")


@pytest.mark.parametrize("damage", ["truncate", "empty", "junk", "flip"])
def test_a_damaged_log_is_named_moved_to_corrupt_and_run_again(tmp_path, finished, twin, damage):
    trials = _copy_trials(finished, tmp_path)
    victim = trials / "g10-s001.mcap"
    data = bytearray(victim.read_bytes())
    if damage == "truncate":
        data = data[: len(data) // 2]
    elif damage == "empty":
        data = bytearray()
    elif damage == "junk":
        data = bytearray(b"not an mcap file at all" * 10)
    else:  # one byte inside the first chunk's compressed records
        data[_first_chunk_middle(bytes(data))] ^= 0xFF
    victim.write_bytes(bytes(data))
    with pytest.raises(LogError, match="g10-s001.mcap"):
        validate_trial_file(victim)
    runner = CampaignRunner(_config(), tmp_path, [TwinBackend(twin)], progress=False)
    runner.run()
    (moved, why), = runner.summary.corrupt
    assert moved == trials / "corrupt" / "g10-s001.mcap" and moved.exists()
    assert "g10-s001.mcap" in why
    assert runner.summary.complete  # it ran again
    validate_trial_file(trials / "g10-s001.mcap")
    assert f"bad trial log moved to {moved}" in runner.summary.text()


def test_a_copy_in_a_sub_folder_is_not_counted_and_a_renamed_copy_is_refused(tmp_path, finished):
    trials = _copy_trials(finished, tmp_path)
    (trials / "sub").mkdir()
    (trials / "sub" / "g10-s000.mcap").write_bytes((trials / "g10-s000.mcap").read_bytes())
    assert [o.record.trial_id for o in load_outcomes(trials)] == ["g10-s000", "g10-s001"]
    (trials / "g10-s007.mcap").write_bytes((trials / "g10-s000.mcap").read_bytes())
    with pytest.raises(LogError, match="holds trial 'g10-s000', not 'g10-s007'"):
        load_outcomes(trials)


def test_report_names_a_bad_log_moves_it_and_exits_non_zero(tmp_path, finished, capsys):
    from tensegrity_eval.cli import main

    trials = _copy_trials(finished, tmp_path)
    (trials / "g10-s000.mcap").write_bytes(b"")
    assert main(["report", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "g10-s000.mcap" in err and "corrupt" in err
    assert (trials / "corrupt" / "g10-s000.mcap").exists()
    assert (tmp_path / "report.md").exists()  # the good trials still make a report


def test_a_second_campaign_on_the_same_out_dir_fails_at_once(tmp_path):
    with out_dir_lock(tmp_path):
        with pytest.raises(CampaignError, match=f"another campaign .* is writing to {tmp_path}"):
            with out_dir_lock(tmp_path):
                pass
    with out_dir_lock(tmp_path):  # released: the next run may go
        pass


def test_an_out_dir_that_cannot_be_written_is_one_line_naming_it(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(CampaignError, match=f"cannot write to {afile}"):
        with out_dir_lock(afile):
            pass
    with pytest.raises(CampaignError, match=f"cannot write to {afile / 'sub'}"):
        with out_dir_lock(afile / "sub"):
            pass


def test_a_campaign_cli_run_into_a_file_exits_with_one_line(tmp_path, capsys):
    from tensegrity_eval.cli import main

    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["campaign", "robustness", "--samples", "1", "--gaits", "1",
                 "--out", str(afile), "--no-progress"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"tensegrity-eval campaign: cannot write to {afile}: File exists"]


def test_a_full_disk_ends_the_campaign_with_the_path_and_keeps_finished_trials(small_tmpfs, twin):
    mnt = small_tmpfs
    runner = CampaignRunner(_config(samples=50), mnt, [TwinBackend(twin)], progress=False)
    with pytest.raises(CampaignError, match=f"cannot write trial log {mnt}/trials/.*No space"):
        runner.run()
    kept = trial_files(mnt / "trials")
    assert kept and all(validate_trial_file(p) for p in kept)
    assert not runner.summary.complete


@pytest.mark.parametrize("engine", ["local", "dask"])
@pytest.mark.parametrize("disk", ["a full tmpfs", "fsync says ENOSPC"])
def test_a_trial_log_the_local_or_dask_engine_cannot_write_leaves_no_part_file(
        engine, disk, tmp_path, request, monkeypatch):
    """Issue 34, item 4: on a full disk the local and Dask engines (the driver writes the
    log a worker returned) left a 0-byte ``<trial>.mcap.part``; the graph engine's
    TrialLog removes its .part (abandon). A failed write now leaves none either."""
    import concurrent.futures
    import errno
    import os

    from tensegrity_eval.campaigns.plans import LoggedTrial
    from tensegrity_eval.runtime.executors import ProcessExecutor
    from tensegrity_msgs_py.interfaces import TrialRecord

    if disk == "a full tmpfs":
        root = request.getfixturevalue("small_tmpfs")
        with pytest.raises(OSError, match="No space"):  # fill it: nothing more fits
            (root / "filler").write_bytes(b"\0" * (1 << 20))
    else:  # where no tmpfs can be mounted: the disk is found full when the data is synced
        root = tmp_path

        def full(fd):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        monkeypatch.setattr(os, "fsync", full)
    trials = root / "trials"
    trials.mkdir()
    record = TrialRecord("robustness", "g10-s000", 10, "TO-11", "TC-6", "TC-6", {}, 0, "success")
    done: concurrent.futures.Future = concurrent.futures.Future()
    done.set_result((LoggedTrial(record, {}, None), b"\0" * 4096))  # what a worker returns
    eng = ProcessExecutor(_config(), trials, engine)  # not entered: no workers needed
    with pytest.raises(CampaignError, match=f"cannot write trial log {trials}/g10-s000.mcap: "
                                            "No space left on device"):
        eng.result(done)
    assert sorted(p.name for p in trials.iterdir()) == []


def test_a_flipped_byte_inside_a_chunk_of_messages_is_detected(tmp_path, finished):
    """The audit's case: a flipped byte inside a chunk was counted silently."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from tensegrity_eval.logs.mcaplog import TrialLog, read_trial_metadata
    from tensegrity_msgs_py import interfaces as I

    record, extra = read_trial_metadata(finished / "trials" / "g10-s000.mcap")
    path = tmp_path / "g10-s000.mcap"
    with TrialLog(path) as log:
        for k in range(300):
            msg = JointState(name=["A1"], position=[0.2 + k * 1e-5])
            log.write("actuator_state", "sensor_msgs/msg/JointState", I.STATE_QOS,
                      serialize_message(msg), k * 10_000_000)
        log.commit(record, extra)
    validate_trial_file(path)  # intact
    data = bytearray(path.read_bytes())
    data[200] ^= 0x01  # inside the first chunk (the header and schemas take < 200 bytes)
    path.write_bytes(bytes(data))
    with pytest.raises(LogError, match="g10-s000.mcap"):
        validate_trial_file(path)


def test_an_edited_trial_record_is_detected(tmp_path, finished):
    """The reviewer's case: one digit of `travel` changed in a committed log was accepted
    (metadata records are not covered by chunk CRCs); the record now carries a digest."""
    trials = _copy_trials(finished, tmp_path)
    victim = trials / "g10-s000.mcap"
    data = victim.read_bytes()
    record = validate_trial_file(victim)[0]
    old = f"{record.sim_duration!r}".encode()
    assert data.count(old) == 1
    victim.write_bytes(data.replace(old, old[:-1] + (b"1" if old[-1:] != b"1" else b"2")))
    with pytest.raises(LogError, match="does not match its digest"):
        validate_trial_file(victim)


def test_resuming_into_a_directory_of_another_plan_is_refused(tmp_path, finished, twin):
    _copy_trials(finished, tmp_path)
    other = load_config("robustness", overrides={"samples": 3, "gaits": [10], "workers": 1})
    with pytest.raises(CampaignError, match="another plan"):
        CampaignRunner(other, tmp_path, [TwinBackend(twin)], progress=False).run()
    renamed = load_config("robustness", overrides={"samples": 2, "gaits": [10], "workers": 1,
                                                   "campaign": "other"})
    with pytest.raises(CampaignError, match="belongs to campaign 'robustness'"):
        CampaignRunner(renamed, tmp_path, [TwinBackend(twin)], progress=False).run()


class _Refusing(TwinBackend):
    """The twin, refusing the configuration of its first ``refusals`` trials (a robot
    node that rejects the trial's values: logged ``rejected``, never counted)."""

    def __init__(self, physics, refusals: int):
        super().__init__(physics)
        self.refusals = refusals

    def configure(self, values) -> None:
        if self.refusals > 0:
            self.refusals -= 1
            raise BackendError("the robot refused tendon_stiffness (planted)")
        super().configure(values)


def test_a_rejected_trial_keeps_the_campaign_incomplete_and_runs_again_on_resume(tmp_path, twin):
    """A campaign was 'complete' with a rejected trial in it (logged, never counted, never
    run again): complete means every repeat counted, infeasible or diverged."""
    runner = CampaignRunner(_config(samples=1), tmp_path, [_Refusing(twin, 1)], progress=False)
    runner.run()
    s = runner.summary
    assert not s.complete and s.missing == [] and s.counted == 0
    assert s.rejected == [("g10-s000", "the robot refused tendon_stiffness (planted)")]
    assert "INCOMPLETE: 1 trial(s) were rejected and not counted" in s.text()
    again = CampaignRunner(_config(samples=1), tmp_path, [TwinBackend(twin)], progress=False)
    outcomes = again.run()
    assert again.summary.complete and again.summary.counted == 1
    assert [o.record.outcome for o in outcomes] != ["rejected"]
    kept = sorted((tmp_path / "trials" / TAINTED_DIR).glob("*.mcap"))
    assert [p.name for p in kept] == ["g10-s000.mcap"]  # the refusal, kept for inspection


class _Diverging(TwinBackend):
    """A twin worker that diverges at the reset of its first ``times`` trials (restarted
    after each, as the graph engine restarts a sim worker)."""

    def __init__(self, physics, times: int):
        super().__init__(physics)
        self.times, self.worker = times, object()

    def reset(self) -> str:
        if self.times > 0:
            self.times -= 1
            raise Diverged("the simulation diverged (planted)")
        return super().reset()

    def recover(self) -> None:
        pass


def test_a_trial_that_diverges_again_on_a_fresh_retry_is_recorded_once_as_diverged(tmp_path, twin):
    """A deterministic twin that diverges diverges again: the campaign tried it three
    times, exited 3 and said 'run again to resume' on every resume."""
    runner = CampaignRunner(_config(samples=1), tmp_path, [_Diverging(twin, 5)], progress=False)
    outcomes = runner.run()
    s = runner.summary
    assert [a[0] for a in s.aborted] == ["g10-s000"]  # one retry, not three
    assert [o.record.outcome for o in outcomes] == ["diverged"]
    assert not outcomes[0].record.counted and s.complete and s.diverged == 1
    assert "1 trial(s) diverged twice on the twin" in s.text()
    assert s.diverged_gaits == {10: 1} and s.text().count("gait 10: 1") == 1
    record, _ = validate_trial_file(tmp_path / "trials" / "g10-s000.mcap")
    assert record.outcome == "diverged" and "again on a fresh retry" in record.reason


def test_a_trial_that_diverges_once_is_run_again_and_counted(tmp_path, twin):
    runner = CampaignRunner(_config(samples=1), tmp_path, [_Diverging(twin, 1)], progress=False)
    outcomes = runner.run()
    assert [a[0] for a in runner.summary.aborted] == ["g10-s000"]
    assert outcomes[0].record.counted and runner.summary.diverged == 0


def test_a_wide_sampling_whose_step_is_unstable_completes_with_its_diverged_trials_per_gait(
        tmp_path):
    """No planted fault: the attack's configuration (std_factor 10, per-actuator
    actuation, uncertain stroke ends) on the local executor. The trials the pre-run check
    names put the payload box beyond the cables' stability limit; they blow up on the
    twin (Bullet's velocity clamp), again on the retry, and are recorded ``diverged``
    once: the campaign completes, says them per gait, and report.md lists them."""
    from tensegrity_eval.campaigns.campaign import unstable_trials
    from tensegrity_eval.runtime.executors import run_executor

    config = load_config("robustness", overrides={
        "std_factor": 10, "actuation": "per_actuator", "stroke_end": "uncertain",
        "samples": 4, "gaits": [1], "workers": 1, "physics": "pybullet"})
    flagged = {tid for tid, _ in unstable_trials(config)}
    summary: list = []
    outcomes, _ = run_executor(config, tmp_path, "local", progress=False, summary=summary)
    s = summary[0]
    diverged = {o.record.trial_id for o in outcomes if o.record.outcome == "diverged"}
    assert diverged and diverged <= flagged, (diverged, flagged)
    assert s.complete and s.diverged == len(diverged) and s.diverged_gaits == {1: len(diverged)}
    assert all(not o.record.counted for o in outcomes if o.record.trial_id in diverged)
    assert f"gait 1: {len(diverged)}" in s.text()
    report = (tmp_path / "report.md").read_text()
    assert "### Diverged trials" in report
    assert f"| 1 | {len(diverged)} | {', '.join(sorted(diverged))} |" in report
