"""``hairpin-watch opcua cert|trust|credentials|check|serve``: the OPC UA hand-off's set-up."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hairpin_watch.commands.signals import stop_on_signals

DESCRIPTION = """\
Set up the OPC UA hand-off of bending programs to the machine (see the README, "OPC UA hand-off").
A PKI folder holds one side's certificate (own/cert.der, own/key.pem) and the peers it trusts
(trusted/); the daemon's is CELL/opcua. A credentials file holds the login (TOML: username,
password) and must be mode 0600.

  cert PKI              create this side's certificate (the daemon: --role client)
  trust PKI CERT        trust the peer's certificate (pinned by its SHA-256)
  credentials FILE      write a credentials file (the password is read from stdin)
  check PKI URL         connect to the machine once; print the security and its accepted job
  serve PKI URL         run the virtual machine's job server (--users FILE), print each job"""


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "opcua",
        help="OPC UA hand-off set-up: certificates, trust, credentials, check, serve",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="opcua_command", metavar="ACTION")
    c = sub.add_parser("cert", help="create own/cert.der and own/key.pem in a PKI folder")
    c.add_argument("pki_dir", metavar="PKI", type=Path)
    c.add_argument(
        "--role",
        choices=("client", "server"),
        default="client",
        help="client: the daemon (default); server: a machine",
    )
    c.add_argument("--name", help="certificate common name (default: hairpin-watch daemon|machine)")
    c.add_argument("--uri", help="ApplicationUri (default: urn:<host>:hairpin-watch:<role>)")
    c.add_argument(
        "--host",
        action="append",
        dest="hosts",
        metavar="HOST",
        help="DNS name in the certificate; repeatable (default: localhost, this host)",
    )
    c.add_argument("--days", type=int, default=1825, help="validity in days (default 1825)")
    c.add_argument("--force", action="store_true", help="replace an existing certificate")
    t = sub.add_parser("trust", help="trust a peer's certificate (copy it into PKI/trusted/)")
    t.add_argument("pki_dir", metavar="PKI", type=Path)
    t.add_argument("cert", metavar="CERT", type=Path, help="the peer's certificate (DER or PEM)")
    k = sub.add_parser("credentials", help="write a credentials file (mode 0600)")
    k.add_argument("file", metavar="FILE", type=Path)
    k.add_argument("--user", required=True, help="the user name")
    for name, text in (
        ("check", "connect once and report"),
        ("serve", "run a machine's job server"),
    ):
        s = sub.add_parser(name, help=text)
        s.add_argument("pki_dir", metavar="PKI", type=Path)
        s.add_argument("url", metavar="URL", help="opc.tcp://HOST:PORT")
    sub.choices["check"].add_argument(
        "--credentials",
        type=Path,
        metavar="FILE",
        help="the daemon's login (default: PKI/credentials.toml)",
    )
    serve = sub.choices["serve"]
    serve.add_argument(
        "--users",
        type=Path,
        required=True,
        metavar="FILE",
        help="the login the machine accepts (a credentials file)",
    )
    serve.add_argument(
        "--store",
        type=Path,
        metavar="FILE",
        help="keep the jobs in this SQLite file (default: memory only)",
    )
    p.set_defaults(func=run, _opcua_parser=p)


def run(args: argparse.Namespace) -> int:
    if not args.opcua_command:
        args._opcua_parser.print_help()
        return 2
    return {
        "cert": _cert,
        "trust": _trust,
        "credentials": _credentials,
        "check": _check,
        "serve": _serve,
    }[args.opcua_command](args)


def _cert(args: argparse.Namespace) -> int:
    from plant_fmu.opcua_security import create_certificate

    own = create_certificate(
        args.pki_dir,
        args.role,
        common_name=args.name,
        uri=args.uri,
        hostnames=args.hosts,
        days=args.days,
        overwrite=args.force,
    )
    print(f"certificate {own.cert_path} (key {own.key_path}, mode 0600)")
    print(f"application uri {own.application_uri}")
    print(f"sha256 {own.fingerprint}")
    print("give the certificate to the peer to trust; compare the sha256 there")
    return 0


def _trust(args: argparse.Namespace) -> int:
    from plant_fmu.opcua_security import describe, read_certificate, trust_certificate

    cert = read_certificate(args.cert)
    path = trust_certificate(args.pki_dir, args.cert)
    print(f"trusted {describe(cert)}")
    print(f"valid {cert.not_valid_before_utc:%Y-%m-%d} to {cert.not_valid_after_utc:%Y-%m-%d}")
    print(path)
    return 0


def _credentials(args: argparse.Namespace) -> int:
    import getpass

    from hairpin_watch.errors import UserError
    from plant_fmu.opcua_security import Credentials, write_credentials

    if sys.stdin.isatty():
        password = getpass.getpass(f"password for {args.user}: ")
    else:
        password = sys.stdin.readline().rstrip("\r\n")
    if not password:
        raise UserError("empty password")
    print(write_credentials(args.file, Credentials(args.user, password)))
    return 0


def _check(args: argparse.Namespace) -> int:
    from hairpin_watch.errors import UserError
    from hairpin_watch.opcua_client import (
        LinkSettings,
        MachineRefused,
        MachineUnreachable,
        check_machine,
    )
    from hairpin_watch.opcua_handoff import CREDENTIALS_FILE

    credentials = args.credentials or args.pki_dir / CREDENTIALS_FILE
    try:
        report = check_machine(LinkSettings(args.url, args.pki_dir, credentials))
    except (MachineRefused, MachineUnreachable) as exc:
        raise UserError(str(exc)) from None
    job = report["accepted_job"]
    print(
        f"{report['url']}: connected, {report['security_policy'].rsplit('#', 1)[-1]} SignAndEncrypt"
    )
    print(f"machine certificate sha256 {report['server_sha256']}")
    if job is None:
        print("accepted job: none")
    else:
        print(f"accepted job: {job['job_order_id']} (sha256 {job['sha256']}, {job['state']})")
    return 0


def _serve(args: argparse.Namespace) -> int:
    stop = stop_on_signals()  # before the imports: a SIGTERM while starting is a stop (exit 0)
    from plant_fmu.opcua_server import MachineServer

    with MachineServer(args.url, args.pki_dir, args.users, store_path=args.store) as server:
        print(f"serving {server.url}", flush=True)
        seen = len(server.jobs())
        while not stop.is_set():
            jobs = server.wait_jobs(seen + 1, 0.5)
            for job in jobs[seen:]:
                print(
                    f"job {job.seq}: {job.job_order_id} sha256 {job.sha256} {job.state}", flush=True
                )
            seen = len(jobs)
    return 0
