"""``--patient ID --db URL`` on the session programs that live below the clinic (issue 12).

``watch`` and the live ``operator`` (``nodes``) and ``experiment`` may not import the clinic (the
layers in ``pyproject.toml``); each takes a hook (``nodes.hooks.SessionHook``) that adds the two
options, checks the database before anything runs and records each finished session through
``clinic.store.record_session`` (via ``clinic.cli.record_result``, as ``demo`` does). ``cli.py``
hands the hooks to the programs.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from pacavatar.clinic.cli import add_db_arguments, check_target, record_result

__all__ = ["ExperimentRecording", "PatientRecording", "experiment_patient"]


class PatientRecording:
    """``--patient ID --db URL`` record the program's session (``source`` names the program).

    With ``needs_recording`` (a live program, which keeps no metrics in memory) the estimates come
    from the program's recording, so ``--patient`` needs ``--record FILE.mcap``."""

    def __init__(self, source: str, needs_recording: bool = False) -> None:
        self.source = source
        self.needs_recording = needs_recording

    def add_arguments(self, p: argparse.ArgumentParser) -> None:
        if not self.needs_recording:
            add_db_arguments(p)
            return
        p.add_argument(
            "--patient",
            default=None,
            metavar="ID",
            help="record the session for this patient in the clinic database (with --record: the estimates "
            "come from the recording)",
        )
        add_db_arguments(p, patient=False)

    def check(self, args: argparse.Namespace) -> str | None:
        if not args.patient:
            return None
        if self.needs_recording and not getattr(args, "record_path", None):
            return "--patient needs --record FILE.mcap: the session's estimates are computed from its recording"
        return check_target(args.db, args.patient)

    def finished(self, args: argparse.Namespace, result: Any) -> str | None:
        if not args.patient:
            return None
        if self.needs_recording:  # a live program: the session lasted as long as it ran
            from pacavatar.config import to_dict

            settings = to_dict(result.config)
            settings["session"] = {**settings.get("session", {}), "duration_s": round(result.wall_s, 3)}
            result = dataclasses.replace(result, config=settings)
        model_dir = getattr(args, "model_dir", None) or getattr(args, "model", None)  # operator --model DIR
        return record_result(args.db, args.patient, result, source=self.source, model_dir=model_dir)


def experiment_patient(patient: str, profile: str) -> str:
    """The patient an experiment's session of ``profile`` is recorded for: one patient per profile."""
    return f"{patient}-{Path(profile).stem}"


class ExperimentRecording:
    """``experiment --patient ID``: every session of the experiment is recorded, one patient per
    profile (``ID-PROFILE``: a profile is one simulated person; its seeds, modes and sessions are
    that person's sessions, told apart by the settings stored with each)."""

    def add_arguments(self, p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--patient",
            default=None,
            metavar="ID",
            help="record every session in the clinic database, one patient per profile: ID-PROFILE",
        )
        add_db_arguments(p, patient=False)

    def check(self, args: argparse.Namespace) -> str | None:
        if not args.patient:
            return None
        for profile in (p.strip() for p in args.profiles.split(",") if p.strip()):
            if (err := check_target(args.db, experiment_patient(args.patient, profile))) is not None:
                return err
        return None

    def finished(self, args: argparse.Namespace, result: Any) -> str | None:
        if not args.patient:
            return None
        pid = experiment_patient(args.patient, result.config.session.profile)
        return record_result(args.db, pid, result, source="experiment")
