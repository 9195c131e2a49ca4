"""``pacavatar watch ... [--patient ID] [--db URL]``: ``nodes/watch.py`` with the session recorded in the
clinic database (issue 12). The clinic sits above ``nodes``, so ``watch`` does not import it: it takes this
hook, which adds the two options, checks the database before the session runs and records it after."""

from __future__ import annotations

import argparse
from typing import Any

from pacavatar.clinic.cli import add_db_arguments, check_target, record_result

__all__ = ["PatientRecording", "main"]


class PatientRecording:
    """``nodes.watch.SessionHook``: ``--patient ID --db URL`` record the watched session."""

    def add_arguments(self, p: argparse.ArgumentParser) -> None:
        add_db_arguments(p)

    def check(self, args: argparse.Namespace) -> str | None:
        return check_target(args.db, args.patient) if args.patient else None

    def finished(self, args: argparse.Namespace, result: Any) -> str | None:
        return record_result(args.db, args.patient, result, source="watch") if args.patient else None


def main(argv: list[str] | None = None) -> int:
    from pacavatar.nodes import watch

    return watch.main(argv, hook=PatientRecording())


if __name__ == "__main__":
    raise SystemExit(main())
