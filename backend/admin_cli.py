"""`genu admin`: create accounts on a real installation, verify the audit log, back up and restore."""

from __future__ import annotations

import argparse
import getpass
import sqlite3
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from backend.accounts import USERNAME_PATTERN, create_account
from backend.audit_anchor import attach_anchor
from backend.audit_chain import append, verify_chain
from backend.backup import backup, restore
from backend.context import Role
from backend.db import Store
from backend.settings import BackendSettings
from controller.contract.errors import ConfigurationError
from controller.settings import load


def _read_password(stdin_password: bool) -> str:
    if stdin_password or not sys.stdin.isatty():
        return sys.stdin.readline().rstrip("\n")
    first = getpass.getpass("password: ")
    if getpass.getpass("again: ") != first:
        raise ValueError("the two passwords differ")
    return first


def _backup_or_restore(args: argparse.Namespace, settings: BackendSettings) -> int:
    try:
        if args.command == "backup":
            result = backup(settings.db_path, args.dest, settings.audit_anchor_dir)
            verb = "backed up"
        else:
            result = restore(args.src, settings.db_path, settings.audit_anchor_dir)
            verb = "restored"
    except (ConfigurationError, OSError, sqlite3.Error) as exc:
        print(f"genu admin {args.command}: {exc}", file=sys.stderr)
        return 2
    print(
        f"{verb} {result.path}: {result.sessions} sessions, audit log intact ({result.audit_records} records)"
    )
    return 0


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="genu admin", description="manage Genu accounts and the audit log")
    parser.add_argument("--db", help="SQLite database file (default from settings)")
    sub = parser.add_subparsers(dest="command", required=True)
    create = sub.add_parser("create", help="create an account; the password is read from the prompt or stdin")
    create.add_argument("--username", required=True)
    create.add_argument("--role", required=True, choices=[r.value for r in Role])
    create.add_argument("--display-name")
    create.add_argument("--password-stdin", action="store_true", help="read the password from stdin")
    sub.add_parser("verify-audit", help="check the audit log's hash chain; exit 1 when tampered with")
    take = sub.add_parser("backup", help="a consistent copy of the database (also while it records)")
    take.add_argument("dest", type=Path, help="a new or empty folder for the copy")
    back = sub.add_parser("restore", help="replace the database by a backup (stop genu serve first)")
    back.add_argument("src", type=Path, help="a folder written by `genu admin backup`")
    args = parser.parse_args(list(argv))
    settings = load(BackendSettings, **({"db_path": args.db} if args.db else {}))
    if args.command in ("backup", "restore"):
        return _backup_or_restore(args, settings)
    store = Store(settings.db_path, settings.migrations_dir)
    anchor = attach_anchor(store, settings)
    try:
        if args.command == "create":
            import re

            if not re.match(USERNAME_PATTERN, args.username):
                print(f"genu admin: username must match {USERNAME_PATTERN}", file=sys.stderr)
                return 2
            try:
                password = _read_password(args.password_stdin)
                with store.write() as db:
                    account_id = create_account(
                        db,
                        username=args.username,
                        display_name=args.display_name or args.username,
                        role=Role(args.role),
                        password=password,
                        now=time.time(),
                    )
                    append(
                        db,
                        at_unix_s=time.time(),
                        account_id=None,
                        action="account.create.cli",
                        target_type="account",
                        target_id=account_id,
                    )
            except ValueError as exc:
                print(f"genu admin: {exc}", file=sys.stderr)
                return 2
            print(f"created account {account_id} ({args.username}, {args.role})")
            return 0
        with store.read() as db:
            verdict = verify_chain(db, anchor)
        if verdict.ok:
            print(f"audit log intact: {verdict.records} records")
            return 0
        print(f"audit log TAMPERED at record {verdict.first_bad_id}: {verdict.problem}", file=sys.stderr)
        return 1
    finally:
        store.close()
