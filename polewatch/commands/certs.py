"""`polewatch certs --out DIR`: a CA, certificates and Zenoh config files for a secured bus.

What it writes (PEM, keys mode 0600)::

    DIR/ca.pem, DIR/ca.key                    the plant's CA (kept and reused unless --new-ca)
    DIR/router.pem|key                        router: listens on tls/..., serverAuth for --router-host names
    DIR/edge-<site>-<machine>.pem|key         one client certificate per edge (CN edge:<site>:<machine>)
    DIR/worker-<name>.pem|key                 one per worker (CN worker:<name>)
    DIR/api.pem|key                           the API's bus identity (CN api)
    DIR/opcua.der, DIR/opcua-key.pem          the OPC UA gateway's application certificate (self-signed)
    DIR/zenoh/router.json5                    TLS + mTLS, user/password dictionary, access control
    DIR/zenoh/<identity>.json5                each client's TLS + user/password
    DIR/zenoh/users.txt                       the router's user:password dictionary (mode 0600)

Each process is then started with ``--zenoh-config DIR/zenoh/<identity>.json5`` and a ``tls/``
endpoint. Running the command again re-issues every leaf certificate and password from the same CA
(rotation); ``--new-ca`` replaces the CA too (every process must then get its new files).
"""
from __future__ import annotations

import datetime as dt
import ipaddress
import json
import os
import secrets
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import typer

CA_DAYS = 3650
LEAF_DAYS = 397


@dataclass(frozen=True)
class Identity:
    """One bus identity: ``file`` stem of its certificate, ``cn`` its certificate common name."""

    file: str
    cn: str
    role: str  # edge | worker | api | diagnoser
    site: str = ""
    machine: str = ""
    keys: str = ""  # worker: key expression served


def _name(text: str, what: str) -> str:
    from schemas.keys import check_name

    try:
        return check_name(what, text)
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None


def parse_edge(text: str) -> Identity:
    site, sep, machine = text.partition("/")
    if not sep:
        raise typer.BadParameter(f"--edge must be SITE/MACHINE, not {text!r}")
    site, machine = _name(site, "site"), _name(machine, "machine")
    return Identity(f"edge-{site}-{machine}", f"edge:{site}:{machine}", "edge", site=site, machine=machine)


def parse_worker(text: str) -> Identity:
    name, sep, keys = text.partition("=")
    name = _name(name, "worker")
    keys = keys if sep else "pw/**"
    if not keys.startswith("pw/") or any(c in keys for c in " $#?"):
        raise typer.BadParameter(f"--worker keys must be a key expression under pw/, not {keys!r}")
    return Identity(f"worker-{name}", f"worker:{name}", "worker", keys=keys)


def _private_key():
    from cryptography.hazmat.primitives.asymmetric import ec

    return ec.generate_private_key(ec.SECP256R1())


def _write_key(path: Path, key) -> None:
    from cryptography.hazmat.primitives import serialization

    data = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())
    _write_private(path, data)


def _write_private(path: Path, data: bytes) -> None:
    path.unlink(missing_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _subject(cn: str):
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "PoleWatch"),
                      x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC) - dt.timedelta(minutes=5)  # tolerate small clock skew


def make_ca(out: Path, new: bool = False):
    """Load ``out/ca.pem`` + ``ca.key``, or create them (``new``: always create)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization

    cert_path, key_path = out / "ca.pem", out / "ca.key"
    if not new and cert_path.is_file() and key_path.is_file():
        return (x509.load_pem_x509_certificate(cert_path.read_bytes()),
                serialization.load_pem_private_key(key_path.read_bytes(), None))
    key = _private_key()
    name = _subject("PoleWatch bus CA")
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(_now())
            .not_valid_after(_now() + dt.timedelta(days=CA_DAYS))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                         content_commitment=False, key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .sign(key, hashes.SHA256()))
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    _write_key(key_path, key)
    return cert, key


def issue(out: Path, stem: str, cn: str, ca, *, server_names: Sequence[str] = (), client: bool = True) -> None:
    """Write ``out/<stem>.pem`` and ``.key``: a leaf certificate for ``cn`` signed by ``ca``.

    ``server_names`` (DNS names or IP addresses) make it a TLS server certificate for them too."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.x509.oid import ExtendedKeyUsageOID

    ca_cert, ca_key = ca
    key = _private_key()
    usages = ([ExtendedKeyUsageOID.SERVER_AUTH] if server_names else []) + ([ExtendedKeyUsageOID.CLIENT_AUTH] if client else [])
    builder = (x509.CertificateBuilder().subject_name(_subject(cn)).issuer_name(ca_cert.subject)
               .public_key(key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(_now()).not_valid_after(_now() + dt.timedelta(days=LEAF_DAYS))
               .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
               .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
               .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False))
    if server_names:
        alt: list[x509.GeneralName] = []
        for n in server_names:
            try:
                alt.append(x509.IPAddress(ipaddress.ip_address(n)))
            except ValueError:
                alt.append(x509.DNSName(n))
        builder = builder.add_extension(x509.SubjectAlternativeName(alt), critical=False)
    cert = builder.sign(ca_key, hashes.SHA256())
    (out / f"{stem}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    _write_key(out / f"{stem}.key", key)


def issue_opcua(out: Path, hosts: list[str], uri: str) -> None:
    """A self-signed OPC UA application instance certificate (DER) and its key (PEM) for asyncua.

    OPC UA wants the application URI in the subjectAltName and both client and server usage."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import rsa
    from cryptography.x509.oid import ExtendedKeyUsageOID

    key = rsa.generate_private_key(public_exponent=65537, key_size=2048)  # Basic256Sha256 needs RSA
    name = _subject("PoleWatch OPC UA gateway")
    alt: list[x509.GeneralName] = [x509.UniformResourceIdentifier(uri)]
    for h in hosts:
        try:
            alt.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            alt.append(x509.DNSName(h))
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(_now())
            .not_valid_after(_now() + dt.timedelta(days=LEAF_DAYS))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=True, key_encipherment=True,
                                         data_encipherment=True, key_agreement=False, key_cert_sign=False,
                                         crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.SubjectAlternativeName(alt), critical=False)
            .sign(key, hashes.SHA256()))
    (out / "opcua.der").write_bytes(cert.public_bytes(serialization.Encoding.DER))
    _write_key(out / "opcua-key.pem", key)


def write_bus_files(out: Path, identities: list[Identity], router_hosts: list[str], *, new_ca: bool = False,
                    users: bool = True, opcua_uri: str = "urn:polewatch:opcua") -> dict[str, str]:
    """Everything for one secured bus under ``out``; returns {identity file stem: config path}."""
    from schemas.bus import client_security_config, router_acl, router_security_config

    out.mkdir(parents=True, exist_ok=True)
    zdir = out / "zenoh"
    zdir.mkdir(exist_ok=True)
    ca = make_ca(out, new=new_ca)
    issue(out, "router", "router", ca, server_names=router_hosts)
    passwords = {i.file: secrets.token_urlsafe(24) for i in identities} if users else {}
    written: dict[str, str] = {}
    for ident in identities:
        issue(out, ident.file, ident.cn, ca)
        conf = client_security_config(ca=out / "ca.pem", cert=out / f"{ident.file}.pem", key=out / f"{ident.file}.key",
                                      user=ident.file if users else None, password=passwords.get(ident.file))
        path = zdir / f"{ident.file}.json5"
        _write_private(path, json.dumps(conf, indent=2).encode())
        written[ident.file] = str(path)
    if users:
        _write_private(zdir / "users.txt", "".join(f"{u}:{p}\n" for u, p in passwords.items()).encode())
    acl = router_acl([(i.role, i.cn, i.file if users else None, i.site, i.machine, i.keys) for i in identities])
    conf = router_security_config(ca=out / "ca.pem", cert=out / "router.pem", key=out / "router.key",
                                  users_file=zdir / "users.txt" if users else None, acl=acl)
    _write_private(zdir / "router.json5", json.dumps(conf, indent=2).encode())
    written["router"] = str(zdir / "router.json5")
    issue_opcua(out, router_hosts, opcua_uri)
    return written


def register(app: typer.Typer) -> None:
    @app.command("certs")
    def certs(
        out: Path = typer.Option(..., help="directory to write the CA, certificates and Zenoh configs into"),
        edge: list[str] = typer.Option([], help="an edge identity SITE/MACHINE (repeat)"),
        worker: list[str] = typer.Option(["worker=pw/**"], help="a worker identity NAME=KEYS, e.g. "
                                         "'wa=pw/site-a/**' (repeat)"),
        router_host: list[str] = typer.Option(["localhost", "127.0.0.1"], help="names and addresses the router's "
                                              "certificate is valid for (repeat)"),
        users: bool = typer.Option(True, "--users/--no-users", help="also user/password authentication on the bus"),
        new_ca: bool = typer.Option(False, "--new-ca", help="replace an existing CA in DIR (rotates every trust)"),
    ) -> None:
        """Generate a bus CA, router/worker/edge/API/diagnoser certificates, Zenoh configs with access control."""
        identities = [parse_edge(e) for e in edge] + [parse_worker(w) for w in worker]
        identities += [Identity("api", "api", "api"), Identity("diagnoser", "diagnoser", "diagnoser")]
        stems = [i.file for i in identities]
        if len(set(stems)) != len(stems):
            raise typer.BadParameter("an identity is given twice")
        written = write_bus_files(out, identities, router_host, new_ca=new_ca, users=users)
        for stem, path in written.items():
            typer.echo(f"{stem:32s} {path}")
        typer.echo(f"OPC UA certificate {out / 'opcua.der'} (key {out / 'opcua-key.pem'})")
