"""A folder's index of the trial logs it has validated: each log's file identity (size,
modification and change times in ns, inode, device) and its trial metadata record as
stored, so the next read of the folder -- a resume, a report, a calibration reading its
bank -- checks again only the logs that changed since.

Validating a log reads all of it (every chunk's CRC, the message count against the
summary: :func:`~tensegrity_eval.logs.mcaplog.validate_trial_file`), ~5 ms a log: 34 s of
CPU for the 6000 logs of a calibration bank, more than the inference. A log is written
once and published by an atomic rename, so its identity changes when anything does (a
rewrite, a copy over it, a truncation, a touch: the change time moves with any write or
rename, and nothing sets it back); an entry whose identity differs, or a log without one,
is validated in full. What an entry gives is what the file gave when it was checked: the
record is parsed from the stored metadata record by the same code, its digest and its
trial id checked again, so an index edited by hand is refused where its record does not
match its digest or the file's name.

The index is ``.validated.json`` beside the logs (:data:`INDEX_NAME`; ``trial_files``
lists ``*.mcap`` only). It is a cache: a missing, unreadable or older-format index is
ignored (every log validated), and one that cannot be written (a read-only folder) is
not written.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

from tensegrity_msgs_py.records import TrialRecord

from tensegrity_eval.logs.errors import LogError
from tensegrity_eval.logs.mcaplog import validated_metadata, validated_trial

#: The index's file name, beside the logs.
INDEX_NAME = ".validated.json"
#: Its format; an index of another version is ignored. Raise it when what a validation
#: checks changes, so that logs checked the old way are checked again.
INDEX_VERSION = 1


def file_identity(st: os.stat_result) -> list[int]:
    """What identifies one version of a file: size [bytes], modification and change times
    [ns], inode and device."""
    return [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino, st.st_dev]


@dataclass
class ValidatedLogs:
    """The validation index of the trial logs in ``directory``, as a context manager:
    entered it reads the index, :meth:`validate` answers from it or validates, and
    leaving it writes the index back (``save=False``: never written, a read that must
    leave the folder as it was)."""

    directory: Path
    save: bool = True
    hits: int = 0  #: logs answered from the index
    checked: int = 0  #: logs validated in full
    unwritable: str = ""  #: why the index could not be written ("": it could, or need not)
    _entries: dict[str, dict[str, Any]] = field(default_factory=dict, repr=False)
    _dirty: bool = field(default=False, repr=False)

    def __post_init__(self) -> None:
        self.directory = Path(self.directory)

    @property
    def path(self) -> Path:
        return self.directory / INDEX_NAME

    def __enter__(self) -> ValidatedLogs:
        try:
            doc = json.loads(self.path.read_text())
        except (OSError, ValueError):
            return self  # none yet, or not readable: every log is validated
        if isinstance(doc, dict) and doc.get("version") == INDEX_VERSION \
                and isinstance(doc.get("logs"), dict):
            self._entries = doc["logs"]
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self.save:  # every entry is of a log validated: kept whatever ended the read
            self.write()

    def validate(self, path: str | Path) -> tuple[TrialRecord, dict[str, str]]:
        """The record and extra metadata of the trial log at ``path`` (in the directory),
        validated now unless the index holds this version of the file; raises LogError
        naming the file (and forgets its entry) as validation does."""
        path = Path(path)
        try:
            ident = file_identity(path.stat())
        except OSError as e:
            raise LogError(f"{path}: cannot read: {e.strerror}") from None
        entry = self._entries.get(path.name)
        if isinstance(entry, dict) and entry.get("file") == ident \
                and isinstance(entry.get("meta"), dict):
            try:
                out = validated_trial(path, entry["meta"])
            except LogError:
                pass  # an entry that does not hold: validate the file itself
            else:
                self.hits += 1
                return out
        self._forget(path.name)
        meta = validated_metadata(path)
        out = validated_trial(path, meta)
        self.checked += 1
        self._entries[path.name] = {"file": ident, "meta": meta}
        self._dirty = True
        return out

    def _forget(self, name: str) -> None:
        if self._entries.pop(name, None) is not None:
            self._dirty = True

    def write(self) -> None:
        """Write the index (its entries of logs still there) if it changed: atomically,
        by a rename; a folder that cannot take it is left as it is (:attr:`unwritable`)."""
        gone = [n for n in self._entries if not (self.directory / n).is_file()]
        for n in gone:
            self._forget(n)
        if not self._dirty:
            return
        tmp = self.directory / f"{INDEX_NAME}.{os.getpid()}.tmp"
        try:
            tmp.write_text(json.dumps({"version": INDEX_VERSION, "logs": self._entries},
                                      separators=(",", ":")))  # key order kept: the file's
            os.replace(tmp, self.path)
        except OSError as e:
            self.unwritable = f"{self.path}: {e.strerror or e}"
            try:
                tmp.unlink()
            except OSError:
                pass
            return
        self._dirty = False
