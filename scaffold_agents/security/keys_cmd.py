"""``scaffold keys``: the fleet's certificate authority and one certificate per process.

    scaffold keys init   --fleet F --out DIR [--host H ...]   CA + every identity of the fleet
    scaffold keys issue  --keys DIR --name NAME [--host H ...] one new or renewed certificate
    scaffold keys rotate --fleet F --keys DIR [--host H ...]   new CA, every certificate re-issued
    scaffold keys list   --keys DIR                            who, issuer, expiry
    scaffold keys export --keys DIR --name NAME --out DIR2     what one machine needs (no CA key)
    scaffold keys zenohd --fleet F [--keys-dir D]               the router's config for the Rust zenohd

See docs/deploy.md, "Security".
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

from scaffold_agents.errors import UserError
from scaffold_agents.runtime.config import Fleet, load_fleet
from scaffold_agents.security.certs import CA_DAYS, LEAF_DAYS, KeyStore, read_certificate
from scaffold_agents.security.identities import fleet_identities
from scaffold_agents.security.tls import zenohd_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="keys_command", metavar="SUBCOMMAND", required=True)
    init = sub.add_parser("init", help="create the fleet's CA and one certificate per process")
    init.add_argument("--fleet", required=True, help="fleet file (TOML)")
    init.add_argument("--out", required=True, help="keys directory to create")
    _common(init)
    init.add_argument("--operator", action="append", default=[], metavar="NAME",
                      help="an operator certificate besides the fleet file's [zenoh.tls] operators (repeatable)")
    init.add_argument("--force", action="store_true", help="replace an existing CA in --out (retires the old files)")

    issue = sub.add_parser("issue", help="issue (or renew) one certificate with the existing CA")
    issue.add_argument("--keys", required=True, help="keys directory (with its ca/ folder)")
    issue.add_argument("--name", required=True, help="common name, e.g. robot-cf3 or operator-alice")
    _common(issue)

    rotate = sub.add_parser("rotate", help="new CA and new keys for every process; the old ones are retired")
    rotate.add_argument("--fleet", required=True, help="fleet file (TOML)")
    rotate.add_argument("--keys", required=True, help="keys directory to rotate")
    _common(rotate)
    rotate.add_argument("--operator", action="append", default=[], metavar="NAME")

    listing = sub.add_parser("list", help="the certificates in a keys directory")
    listing.add_argument("--keys", required=True)

    export = sub.add_parser("export", help="copy ca.crt and one identity's certificate and key to a folder")
    export.add_argument("--keys", required=True)
    export.add_argument("--name", required=True)
    export.add_argument("--out", required=True)

    zenohd = sub.add_parser("zenohd",
                            help="print a Rust zenohd config (JSON) for the fleet's router: TLS and access control")
    zenohd.add_argument("--fleet", required=True, help="fleet file (TOML) with a [zenoh.tls] table")
    zenohd.add_argument("--keys-dir", default=None,
                        help="where ca.crt and router.crt/.key are on the router's machine "
                             "(default: the fleet's keys_dir)")
    zenohd.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                        help="listen here instead of the fleet's [zenoh] router endpoint (repeatable)")


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", action="append", default=[], metavar="HOST",
                        help="a host name or address clients dial to reach the router (repeatable); "
                             "the fleet file's router and connect endpoints are always included")
    parser.add_argument("--days", type=int, default=LEAF_DAYS, help=f"certificate lifetime (default {LEAF_DAYS})")
    parser.add_argument("--ca-days", type=int, default=CA_DAYS, help=f"CA lifetime (default {CA_DAYS})")


def router_hosts(fleet: Fleet, extra: Sequence[str] = ()) -> list[str]:
    """Names and addresses the router's certificate must carry: every host a client dials, plus loopback."""
    hosts = ["localhost", "127.0.0.1", "::1"]
    for endpoint in [*fleet.zenoh.connect, *([fleet.zenoh.router] if fleet.zenoh.router else [])]:
        address = endpoint.partition("/")[2].split("#", 1)[0]
        host = address.rpartition(":")[0].strip("[]")
        if host and host not in ("0.0.0.0", "::") and host not in hosts:
            hosts.append(host)
    return hosts + [h for h in extra if h not in hosts]


def _issue_all(store: KeyStore, fleet: Fleet, operators: list[str], hosts: list[str], days: int) -> list[str]:
    names = []
    for identity in fleet_identities(fleet, operators):
        store.issue(identity.name, hosts=router_hosts(fleet, hosts) if identity.role == "router" else [],
                    days=days, organization=f"scaffold fleet {fleet.name}")
        names.append(identity.name)
    return names


def _check_days(args: argparse.Namespace, new_ca: bool = True) -> None:
    if not 1 <= args.days <= 3650 or not 1 <= args.ca_days <= 7300:
        raise UserError("--days must be within 1..3650 and --ca-days within 1..7300")
    if new_ca and args.days > args.ca_days:
        raise UserError("--days cannot exceed --ca-days: a certificate cannot outlive its CA")


def _summary(store: KeyStore, names: list[str]) -> None:
    ca = read_certificate(store.ca_cert)
    print(f"CA: {ca.subject_cn}, valid until {ca.not_after:%Y-%m-%d} "
          f"({store.ca_key}: keep it off the fleet's machines)")
    for name in names:
        cert = read_certificate(store.cert(name))
        sans = f" [{', '.join(cert.sans)}]" if name == "router" else ""
        print(f"  {name:<20} until {cert.not_after:%Y-%m-%d}{sans}")


def _init(args: argparse.Namespace) -> int:
    _check_days(args)
    fleet = load_fleet(args.fleet)
    store = KeyStore(args.out)
    if store.ca_key.exists() or store.trust_bundle.exists():
        if not args.force:
            raise UserError(f"{args.out} already holds a CA: use `scaffold keys issue` to add a certificate, "
                            f"`scaffold keys rotate` to replace them all, or --force")
        store.retire(store.names(), ca=True)
    store.create_ca(fleet.name, days=args.ca_days)
    names = _issue_all(store, fleet, args.operator, args.host, args.days)
    _summary(store, names)
    if fleet.zenoh.tls is None:
        print(f"next: add to {args.fleet}:\n  [zenoh.tls]\n  keys_dir = \"{args.out}\"\n"
              f"and make every endpoint tls/... with mode = \"client\"", file=sys.stderr)
    return 0


def _issue(args: argparse.Namespace) -> int:
    _check_days(args, new_ca=False)
    store = KeyStore(args.keys)
    if store.has_ca:
        ca_days_left = read_certificate(store.ca_cert).days_left
        if args.days > ca_days_left:
            raise UserError(f"the CA expires in {ca_days_left:.0f} days, before a {args.days}-day certificate "
                            f"would: give --days {int(ca_days_left)} or rotate the CA (scaffold keys rotate)")
    hosts = list(args.host)
    existed = store.cert(args.name).exists()
    if existed and not hosts:
        # A renewal keeps the names the old certificate answered to (the router's hosts).
        hosts = [san.split(":", 1)[1] for san in read_certificate(store.cert(args.name)).sans
                 if san != f"DNS:{args.name}"]
    elif args.name == "router" and not hosts:
        hosts = ["localhost", "127.0.0.1", "::1"]
    if existed:
        store.retire([args.name], ca=False)
    cert = read_certificate(store.issue(args.name, hosts=hosts, days=args.days))
    print(f"{'renewed' if existed else 'issued'} {cert.subject_cn} until {cert.not_after:%Y-%m-%d}: "
          f"{store.cert(args.name)}, {store.key(args.name)}")
    return 0


def _rotate(args: argparse.Namespace) -> int:
    _check_days(args)
    fleet = load_fleet(args.fleet)
    store = KeyStore(args.keys)
    if not store.has_ca:
        raise UserError(f"{args.keys} holds no CA to rotate: scaffold keys init --fleet {args.fleet} --out {args.keys}")
    # Operators added with `issue` since init keep their place.
    extra_operators = [n.removeprefix("operator-") for n in store.names() if n.startswith("operator-")]
    retired = store.retire(store.names(), ca=True)
    store.create_ca(fleet.name, days=args.ca_days)
    names = _issue_all(store, fleet, [*extra_operators, *args.operator], args.host, args.days)
    _summary(store, names)
    print(f"old CA and certificates moved to {retired}; copy the new files to every machine, "
          f"then restart every process (docs/deploy.md, Security)", file=sys.stderr)
    return 0


def _list(args: argparse.Namespace) -> int:
    store = KeyStore(args.keys)
    if not store.trust_bundle.exists():
        raise UserError(f"{args.keys}: no ca.crt (not a keys directory)")
    if store.has_ca:
        ca = read_certificate(store.ca_cert)
        print(f"CA {ca.subject_cn} until {ca.not_after:%Y-%m-%d} ({ca.days_left:.0f} days)")
    else:
        print("no CA key here (a machine's copy): only ca.crt and its own certificates")
    for name in store.names():
        cert = read_certificate(store.cert(name))
        warn = "  EXPIRES SOON" if cert.days_left < 30 else ""
        print(f"  {name:<20} issuer {cert.issuer_cn!r}, until {cert.not_after:%Y-%m-%d} "
              f"({cert.days_left:.0f} days){warn}")
    return 0


def _export(args: argparse.Namespace) -> int:
    store = KeyStore(args.keys)
    ca, cert, key = store.check_identity(args.name)
    out = KeyStore(args.out)
    out.root.mkdir(parents=True, exist_ok=True)
    out.root.chmod(0o700)
    shutil.copyfile(ca, out.trust_bundle)
    shutil.copyfile(cert, out.cert(args.name))
    out.key(args.name).touch(mode=0o600)
    out.key(args.name).chmod(0o600)
    out.key(args.name).write_bytes(key.read_bytes())
    print(f"{args.out}: ca.crt, {args.name}.crt, {args.name}.key (no CA key)")
    return 0


def _zenohd(args: argparse.Namespace) -> int:
    fleet = load_fleet(args.fleet)
    if fleet.zenoh.tls is None:
        raise UserError(f"{args.fleet} has no [zenoh.tls] table")
    listen = args.listen or ([fleet.zenoh.router] if fleet.zenoh.router else None)
    if not listen:
        raise UserError(f"{args.fleet} has no [zenoh] router endpoint: give --listen tls/0.0.0.0:7447")
    keys_dir = args.keys_dir or str(Path(fleet.zenoh.tls.keys_dir).resolve())
    print(json.dumps(zenohd_config(fleet, keys_dir, listen), indent=2))
    return 0


_COMMANDS = {"init": _init, "issue": _issue, "rotate": _rotate, "list": _list, "export": _export, "zenohd": _zenohd}


def run(args: argparse.Namespace) -> int:
    return _COMMANDS[args.keys_command](args)
