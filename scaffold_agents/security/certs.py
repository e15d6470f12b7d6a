"""The fleet's certificate authority and its certificates, made with the ``openssl`` command.

A keys directory (``scaffold keys init``) looks like this::

    DIR/                      0700
      ca.crt                  the trust bundle every process checks its peers against
      <name>.crt, <name>.key  one certificate and private key (0600) per process
      ca/                     0700: the CA itself. It never leaves the machine it was made on.
        ca.key                0600
        ca.crt
        serials.txt           every serial issued, one hex number a line
      retired/<time>/         what a rotation replaced

``<name>`` is the certificate's common name: ``robot-<id>``, ``lab``, ``mocap``,
``recorder``, ``monitor``, ``operator-<name>`` or ``router``
(:mod:`scaffold_agents.security.identities`). The router's access control
matches that name, so a certificate *is* a role.

Keys are ECDSA P-256 (small, fast handshakes, supported by rustls). Each leaf
certificate is good for both ends of a TLS link (``serverAuth`` and
``clientAuth``) and carries ``subjectAltName``\\ s: ``DNS:<name>`` always, and
the router's certificate also the host names and addresses clients dial, which
clients check (``verify_name_on_connect``). The CA is ``pathlen:0``: it signs
leaves only.
"""

from __future__ import annotations

import ipaddress
import os
import re
import secrets
import shutil
import stat
import subprocess
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from scaffold_agents.errors import UserError

CA_DAYS = 1825
LEAF_DAYS = 365
NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,63}$")
_KEY_MODE = 0o600
_DIR_MODE = 0o700


class KeysError(UserError):
    """A keys directory that is missing, incomplete or unsafe, or openssl failing."""


def _openssl(*args: str, cwd: Path | None = None) -> str:
    exe = shutil.which("openssl")
    if exe is None:
        raise KeysError("the openssl command is not installed (apt-get install openssl)")
    # A private key must never exist with looser permissions, not even for an instant.
    old_umask = os.umask(0o077)
    try:
        proc = subprocess.run([exe, *args], cwd=cwd, capture_output=True, text=True, timeout=60)
    finally:
        os.umask(old_umask)
    if proc.returncode != 0:
        why = proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else proc.returncode
        raise KeysError(f"openssl {args[0]} failed: {why}")
    return proc.stdout


def _san_entries(name: str, hosts: list[str]) -> list[str]:
    entries = [f"DNS:{name}"]
    for host in hosts:
        try:
            entries.append(f"IP:{ipaddress.ip_address(host.strip('[]'))}")
        except ValueError:
            if not re.match(r"^[A-Za-z0-9*]([A-Za-z0-9.-]{0,252})$", host):
                raise KeysError(f"{host!r} is neither an IP address nor a host name") from None
            entries.append(f"DNS:{host}")
    seen: list[str] = []
    for entry in entries:
        if entry not in seen:
            seen.append(entry)
    return seen


def _check_name(name: str) -> str:
    if not NAME.match(name):
        raise KeysError(f"{name!r} cannot be a certificate name (a letter, then letters, digits, '_' or '-')")
    return name


def _secure_dir(path: Path) -> None:
    path.mkdir(parents=True, exist_ok=True)
    path.chmod(_DIR_MODE)


@dataclass(frozen=True)
class Certificate:
    """What ``openssl x509`` says about one certificate file."""

    path: Path
    subject_cn: str
    issuer_cn: str
    serial: str
    not_after: datetime
    sans: tuple[str, ...]

    @property
    def days_left(self) -> float:
        return (self.not_after - datetime.now(timezone.utc)).total_seconds() / 86400


def _common_name(block: str) -> str:
    match = re.search(r"commonName\s*=\s*(.+)", block)
    return match.group(1).strip() if match else ""


def _field(pattern: str, text: str, path: Path) -> str:
    found = re.search(pattern, text)
    if found is None:
        raise KeysError(f"{path}: openssl printed no {pattern.split('=')[0]} for it")
    return found.group(1)


def read_certificate(path: Path) -> Certificate:
    text = _openssl("x509", "-in", str(path), "-noout", "-subject", "-issuer", "-serial", "-enddate",
                    "-ext", "subjectAltName", "-nameopt", "multiline")
    subject_block, _, rest = text.partition("issuer=")
    subject_cn, issuer_cn = _common_name(subject_block), _common_name(rest)
    serial = _field(r"serial=([0-9A-Fa-f]+)", text, path).lower()
    end = _field(r"notAfter=(.+)", text, path).strip()
    not_after = datetime.strptime(end, "%b %d %H:%M:%S %Y %Z").replace(tzinfo=timezone.utc)
    sans: tuple[str, ...] = ()
    if "Subject Alternative Name" in text:
        line = text.split("Subject Alternative Name", 1)[1].splitlines()[1]
        sans = tuple(part.strip().replace("IP Address:", "IP:") for part in line.split(","))
    return Certificate(path, subject_cn, issuer_cn, serial, not_after, sans)


class KeyStore:
    """One keys directory: paths, and the operations that write it."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    # -- paths ---------------------------------------------------------------------------
    @property
    def trust_bundle(self) -> Path:
        return self.root / "ca.crt"

    @property
    def ca_dir(self) -> Path:
        return self.root / "ca"

    @property
    def ca_key(self) -> Path:
        return self.ca_dir / "ca.key"

    @property
    def ca_cert(self) -> Path:
        return self.ca_dir / "ca.crt"

    def cert(self, name: str) -> Path:
        return self.root / f"{_check_name(name)}.crt"

    def key(self, name: str) -> Path:
        return self.root / f"{_check_name(name)}.key"

    def names(self) -> list[str]:
        """Every identity with a certificate here."""
        return sorted(p.stem for p in self.root.glob("*.crt") if p.name != "ca.crt")

    @property
    def has_ca(self) -> bool:
        return self.ca_key.exists() and self.ca_cert.exists()

    # -- checks used by every process --------------------------------------------------------
    def check_identity(self, name: str) -> tuple[Path, Path, Path]:
        """(trust bundle, certificate, key) for ``name``; KeysError if one is missing or the key is exposed."""
        paths = (self.trust_bundle, self.cert(name), self.key(name))
        for path in paths:
            if not path.is_file():
                hint = ("" if self.root.is_dir()
                        else f" (no directory {self.root}: scaffold keys init --fleet F --out {self.root})")
                raise KeysError(f"TLS: {path} is missing{hint}; the certificate of {name!r} is made by "
                                f"`scaffold keys init` or `scaffold keys issue --keys {self.root} --name {name}`")
        mode = stat.S_IMODE(paths[2].stat().st_mode)
        if mode & 0o077:
            raise KeysError(f"TLS: {paths[2]} is readable by others (mode {mode:o}): chmod 600 {paths[2]}")
        return paths

    # -- writing ----------------------------------------------------------------------------
    def create_ca(self, fleet_name: str, days: int = CA_DAYS) -> Certificate:
        """A new CA key and self-signed certificate; the trust bundle becomes this CA alone."""
        _secure_dir(self.root)
        _secure_dir(self.ca_dir)
        with tempfile.TemporaryDirectory(dir=self.ca_dir) as tmp:
            key, cert = Path(tmp) / "ca.key", Path(tmp) / "ca.crt"
            stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M")
            _openssl("req", "-x509", "-new", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
                     "-nodes", "-keyout", str(key), "-out", str(cert), "-days", str(days), "-sha256",
                     "-subj", f"/O=scaffold fleet {fleet_name}/CN=scaffold {fleet_name} CA {stamp}",
                     "-addext", "basicConstraints=critical,CA:TRUE,pathlen:0",
                     "-addext", "keyUsage=critical,keyCertSign,cRLSign",
                     "-addext", "subjectKeyIdentifier=hash",
                     "-set_serial", "0x" + secrets.token_hex(16))
            key.chmod(_KEY_MODE)
            os.replace(key, self.ca_key)
            os.replace(cert, self.ca_cert)
        _write_public(self.trust_bundle, self.ca_cert.read_bytes())
        (self.ca_dir / "serials.txt").touch(mode=0o600)
        return read_certificate(self.ca_cert)

    def issue(self, name: str, *, hosts: Sequence[str] = (), days: int = LEAF_DAYS,
              organization: str = "scaffold") -> Path:
        """A new private key and a certificate for ``name`` signed by this directory's CA (replacing any);
        returns the certificate's path."""
        _check_name(name)
        if not self.has_ca:
            raise KeysError(f"{self.ca_key} is missing: the CA's private key is needed to sign "
                            f"(it stays on the machine that ran `scaffold keys init`)")
        serial = secrets.token_hex(16)
        with tempfile.TemporaryDirectory(dir=self.root) as tmp:
            tmpdir = Path(tmp)
            key, csr, cert, ext = (tmpdir / n for n in ("leaf.key", "leaf.csr", "leaf.crt", "ext.cnf"))
            ext.write_text(
                "[leaf]\n"
                "basicConstraints = critical, CA:FALSE\n"
                "keyUsage = critical, digitalSignature\n"
                "extendedKeyUsage = serverAuth, clientAuth\n"
                f"subjectAltName = {', '.join(_san_entries(name, list(hosts)))}\n"
                "subjectKeyIdentifier = hash\n"
                "authorityKeyIdentifier = keyid\n"
            )
            _openssl("req", "-new", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
                     "-keyout", str(key), "-out", str(csr), "-subj", f"/O={organization}/CN={name}")
            _openssl("x509", "-req", "-in", str(csr), "-CA", str(self.ca_cert), "-CAkey", str(self.ca_key),
                     "-set_serial", "0x" + serial, "-days", str(days), "-sha256",
                     "-extfile", str(ext), "-extensions", "leaf", "-out", str(cert))
            key.chmod(_KEY_MODE)
            os.replace(key, self.key(name))
            _write_public(self.cert(name), cert.read_bytes())
        with open(self.ca_dir / "serials.txt", "a") as serials:
            serials.write(f"{serial} {name} {datetime.now(timezone.utc):%Y-%m-%dT%H:%M:%SZ}\n")
        return self.cert(name)

    def retire(self, names: list[str], *, ca: bool) -> Path:
        """Move ``names``' files (and the CA's, if ``ca``) to ``retired/<time>/``; return that folder."""
        folder = self.root / "retired" / datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ")
        _secure_dir(folder.parent)
        _secure_dir(folder)
        for name in names:
            for path in (self.cert(name), self.key(name)):
                if path.exists():
                    os.replace(path, folder / path.name)
        if ca:
            _secure_dir(folder / "ca")
            for path in (self.ca_key, self.ca_cert, self.trust_bundle):
                if path.exists():
                    os.replace(path, folder / ("ca" if path.parent == self.ca_dir else "") / path.name)
        return folder


def _write_public(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    tmp.chmod(0o644)
    os.replace(tmp, path)
