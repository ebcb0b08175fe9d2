"""A run's output directory: ``results.json``, ``chains.jsonl`` and ``videos/``.

Crash safety: ``chains.jsonl`` gets one line per finished chain, flushed and fsynced before the
run moves on, so a killed run loses at most the chains that were in flight. ``results.json``
is replaced atomically (write a temporary file, then ``os.replace``) and says
``"complete": false`` until the last chain is in.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from susie_bench.evaluation.errors import RunConfigError
from susie_bench.files import atomic_path, write_json_atomic

RESULTS_FILE = "results.json"
CHAINS_FILE = "chains.jsonl"
VIDEOS_DIR = "videos"
# The run settings that must match for --resume to continue a chained run: everything that
# changes what a chain does. Workers, batch size and videos do not, by construction. (Each
# protocol names its own: susie_bench.evaluation.protocols.)
RESUME_KEYS = ("protocol", "agent", "env", "seed", "ep_len", "num_chains", "instructions", "task_suite", "obs_mode",
               "agent_checkpoints", "threads_per_worker")
# Keys that a results.json written before they existed lacks, read as these values on resume.
RESUME_DEFAULTS = {"protocol": "chains"}
# Keys that such a results.json lacks and that cannot be known afterwards: not checked then.
UNCHECKED_WHEN_ABSENT = ("agent_checkpoints", "threads_per_worker")


class RunDirError(RunConfigError):
    """The output directory cannot be used as asked (not empty, or a run that does not match)."""


def _normalised(obj: Any) -> Any:
    """The value as it reads back from JSON (tuples become lists, keys strings)."""
    return json.loads(json.dumps(obj))


class RunDirectory:
    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.results_path = self.path / RESULTS_FILE
        self.chains_path = self.path / CHAINS_FILE
        self.videos_path = self.path / VIDEOS_DIR

    # -- opening ---------------------------------------------------------------------------
    def create(self) -> None:
        """Start a new run here; refuses a directory that already has anything in it."""
        if self.path.exists() and not self.path.is_dir():
            raise RunDirError(f"output directory {self.path} is an existing file, not a directory")
        if self.path.exists() and any(self.path.iterdir()):
            if not self.has_run():
                raise RunDirError(
                    f"output directory {self.path} is not empty and holds no run ({RESULTS_FILE} is "
                    f"missing): {self._listing()}; choose a new directory"
                )
            raise RunDirError(
                f"output directory {self.path} is not empty; pass --resume (resume=True) to "
                "continue the run in it, or choose a new directory"
            )
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise RunDirError(f"cannot create output directory {self.path}: {e.strerror or e}") from None
        self._check_writable()

    def stored_setting(self, key: str) -> Any:
        """``key`` of the run here, if there is a readable one (else None): for settings that a
        resume keeps unless told otherwise. :meth:`load_for_resume` checks the file properly."""
        try:
            stored = json.loads(self.results_path.read_text())
        except (OSError, ValueError):
            return None
        return stored.get(key) if isinstance(stored, dict) else None

    def check_resumable(self) -> bool:
        """Whether there is a run here to resume (False: nothing here, a new run may start).

        Refuses a directory with files but no ``results.json``: without it the run's settings
        are unknown, so neither resuming nor starting afresh over those files is safe.
        """
        if self.has_run():
            return True
        if self.path.exists() and not self.path.is_dir():
            raise RunDirError(f"output directory {self.path} is an existing file, not a directory")
        if self.path.exists() and any(self.path.iterdir()):
            raise RunDirError(
                f"cannot resume the run in {self.path}: its {RESULTS_FILE} is missing (it holds "
                f"{self._listing()}), so the run's settings are unknown. Start the run afresh in a new "
                "or empty directory"
            )
        return False

    def _listing(self, limit: int = 5) -> str:
        names = sorted(p.name for p in self.path.iterdir())
        return ", ".join(names[:limit]) + (f" and {len(names) - limit} more" if len(names) > limit else "")

    def _check_writable(self) -> None:
        probe = self.path / ".susie_bench_write_test"
        try:
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as e:
            raise RunDirError(f"cannot write to output directory {self.path}: {e.strerror or e}") from None

    def has_run(self) -> bool:
        return self.results_path.is_file()

    def load_for_resume(
        self, run_settings: Mapping[str, Any], keys: Iterable[str] = RESUME_KEYS
    ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        """The stored results and chain records, after checking that the run settings named by
        ``keys`` match.

        A last line cut short by a kill is dropped (and cut from the file, so appending
        continues cleanly); a broken line anywhere else means the file is corrupt.
        """
        try:
            text = self.results_path.read_text()
        except OSError as e:
            raise RunDirError(f"cannot read {self.results_path}: {e.strerror or e}") from None
        try:
            stored = json.loads(text)
        except json.JSONDecodeError as e:
            what = "is empty" if not text.strip() else f"is not valid JSON ({e})"
            raise RunDirError(
                f"cannot resume the run in {self.path}: {self.results_path} {what}, so the run's "
                "settings are unknown. Start the run afresh in a new or empty directory"
            ) from None
        keys = tuple(keys)
        if isinstance(stored, dict):
            stored = {**{k: v for k, v in RESUME_DEFAULTS.items() if k in keys}, **stored}
            keys = tuple(k for k in keys if k in stored or k not in UNCHECKED_WHEN_ABSENT)
        # Another protocol's run lacks this one's keys: say that, not which keys it lacks.
        if isinstance(stored, dict) and "started_at" in stored and "protocol" in keys \
                and stored["protocol"] != run_settings["protocol"]:
            raise RunDirError(
                f"cannot resume the run in {self.path}: it is a {stored['protocol']} run, not a "
                f"{run_settings['protocol']} one. Use its --protocol, or a new output directory."
            )
        missing = [key for key in (*keys, "started_at", "elapsed_s")
                   if not isinstance(stored, dict) or key not in stored]
        if missing:
            raise RunDirError(
                f"cannot resume the run in {self.path}: {self.results_path} is not a results file of "
                f"susie-bench run (it lacks {', '.join(missing)})"
            )
        mismatched = [
            key for key in keys
            if _normalised(stored.get(key)) != _normalised(run_settings[key])
        ]
        if mismatched:
            details = "; ".join(
                f"{key}: stored {stored.get(key)!r}, now {run_settings[key]!r}" for key in mismatched
            )
            raise RunDirError(
                f"cannot resume the run in {self.path}: its settings differ ({details}). "
                "Use the original settings, or a new output directory."
            )
        self._check_writable()
        return stored, self._read_chain_records()

    def _read_chain_records(self) -> list[dict[str, Any]]:
        if not self.chains_path.exists():
            return []
        data = self.chains_path.read_bytes()
        complete_end = data.rfind(b"\n") + 1  # lines are written whole, "\n" last
        if complete_end < len(data):
            with open(self.chains_path, "r+b") as f:
                f.truncate(complete_end)
                f.flush()
                os.fsync(f.fileno())
        records = []
        for line_no, line in enumerate(data[:complete_end].splitlines(), start=1):
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError as e:
                raise RunDirError(f"{self.chains_path}:{line_no} is not valid JSON ({e})") from None
        return records

    # -- writing ---------------------------------------------------------------------------
    def append_chain(self, record: Mapping[str, Any]) -> None:
        with open(self.chains_path, "a") as f:
            f.write(json.dumps(record) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def rewrite_chains(self, records: Iterable[Mapping[str, Any]]) -> None:
        """Replace chains.jsonl by ``records`` (the final file: one record per chain, in order)."""
        with atomic_path(self.chains_path, fsync=True) as tmp, open(tmp, "w") as f:
            for record in records:
                f.write(json.dumps(record) + "\n")

    def write_results(self, results: Mapping[str, Any]) -> None:
        write_json_atomic(self.results_path, results)
