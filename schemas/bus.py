"""How every PoleWatch process opens its Zenoh session: loopback by default, no multicast.

The Zenoh defaults listen on all interfaces and scout by multicast; a plant network must not see
either unless an operator asks for it, so this is the one place that builds a session config.

Plain TCP on loopback with no configuration file is the default (``make demo``). A secured bus
(docs/security.md) adds a Zenoh configuration file per process, written by ``polewatch certs``
from the builders below: TLS with client certificates (mTLS) on ``tls/`` endpoints, user/password
authentication, and on the router access-control rules that let an edge publish only its own
windows and read only its own acks, and a worker only the slice it serves.
"""
from __future__ import annotations

import json
import socket
from collections.abc import Iterable, Sequence
from os import PathLike

import zenoh

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A port the OS says is free now (for tests and the demo; racy by nature, so bind soon)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def zenoh_config(
    mode: str = "peer",
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    config_file: str | PathLike | None = None,
) -> zenoh.Config:
    """A session config: ``mode`` peer|client|router, explicit endpoints only, scouting off.

    ``config_file``: a Zenoh JSON5 file (TLS, authentication, access control) read first; mode,
    endpoints and scouting are then set here all the same, so a file cannot turn multicast on."""
    if mode not in ("peer", "client", "router"):
        raise ValueError(f"zenoh mode must be peer, client or router, not {mode!r}")
    conf = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return conf


def open_session(mode: str = "peer", listen: Sequence[str] = (), connect: Sequence[str] = (),
                 config_file: str | PathLike | None = None) -> zenoh.Session:
    """Open a session; the caller must ``close()`` it (an open session can hang the exit)."""
    return zenoh.open(zenoh_config(mode, listen, connect, config_file))


# --------------------------------------------------------------------------- secured bus config
# Key names are Zenoh 1.x's (transport/link/tls, transport/auth/usrpwd, access_control).


def _tls(ca: str | PathLike, cert: str | PathLike, key: str | PathLike, *, listen: bool) -> dict:
    side = "listen" if listen else "connect"
    return {"root_ca_certificate": str(ca), f"{side}_private_key": str(key), f"{side}_certificate": str(cert),
            "enable_mtls": True, "verify_name_on_connect": True}


def client_security_config(*, ca: str | PathLike, cert: str | PathLike, key: str | PathLike,
                           user: str | None = None, password: str | None = None) -> dict:
    """The config of an edge, worker or API on a secured bus: TLS to the router, its own client
    certificate (mTLS), and optionally a user name and password."""
    transport: dict = {"link": {"tls": _tls(ca, cert, key, listen=False)}}
    if user is not None:
        if not password:
            raise ValueError("a bus user needs a password")
        transport["auth"] = {"usrpwd": {"user": user, "password": password}}
    return {"transport": transport}


def router_security_config(*, ca: str | PathLike, cert: str | PathLike, key: str | PathLike,
                           users_file: str | PathLike | None = None, acl: dict | None = None) -> dict:
    """The router's config: TLS server certificate, client certificates required (mTLS), the
    ``user:password`` dictionary when ``users_file`` is given, and ``acl`` (see :func:`router_acl`)."""
    transport: dict = {"link": {"tls": _tls(ca, cert, key, listen=True)}}
    if users_file is not None:
        transport["auth"] = {"usrpwd": {"dictionary_file": str(users_file)}}
    conf: dict = {"transport": transport}
    if acl is not None:
        conf["access_control"] = acl
    return conf


def _rule(rid: str, flow: str, messages: list[str], key_exprs: list[str]) -> dict:
    return {"id": rid, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": key_exprs}


def acl_rules(role: str, *, site: str = "", machine: str = "", keys: str = "") -> list[dict]:
    """What one identity may do on the router, as allow rules (everything else is denied).

    * edge ``site/machine``: publish its own windows, poles and gaps (``pw/<site>/<machine>/*/{win,poles,gap}``),
      subscribe to and receive its own acks only, hold its own liveliness token;
    * worker serving ``keys`` (e.g. ``pw/site-a/**``): subscribe to and receive the windows under it,
      publish acks, poles and alarms under it;
    * api: receive windows (live view), alarms and diagnoses, publish alarm events, see liveliness tokens;
    * diagnoser (issue #16): publish run diagnoses and the diagnosis advisories' alarm events.

    Everyone is told which key expressions are subscribed (egress ``declare_subscriber`` on
    ``pw/**``): a declared publisher sends only where it knows of a subscriber, so without it an
    edge's windows would never leave the edge. Knowing a subscription carries no data.
    """
    return [*_role_rules(role, site, machine, keys), _rule("see-subscribers", "egress", ["declare_subscriber"], ["pw/**"])]


def _role_rules(role: str, site: str, machine: str, keys: str) -> list[dict]:
    if role == "edge":
        if not (site and machine):
            raise ValueError("an edge rule needs its site and machine")
        own = f"pw/{site}/{machine}"
        return [
            _rule("publish", "ingress", ["put"], [f"{own}/*/win", f"{own}/*/poles", f"{own}/*/gap"]),
            _rule("ack-subscribe", "ingress", ["declare_subscriber"], [f"{own}/*/ack"]),
            _rule("ack-receive", "egress", ["put"], [f"{own}/*/ack"]),
            _rule("alive", "ingress", ["liveliness_token"], [f"{own}/@alive"]),
        ]
    if role == "worker":
        base = keys.rstrip("/")
        if not base.startswith("pw/"):
            raise ValueError(f"a worker serves a key expression under pw/, not {keys!r}")
        base = base.removesuffix("/win")
        return [
            _rule("subscribe", "ingress", ["declare_subscriber"], [f"{base}/win", f"{base}/gap"]),
            _rule("receive", "egress", ["put"], [f"{base}/win", f"{base}/gap"]),
            _rule("publish", "ingress", ["put"], [f"{base}/ack", f"{base}/poles", f"{base}/alarms"]),
        ]
    if role == "api":
        return [
            _rule("subscribe", "ingress", ["declare_subscriber"], ["pw/**/win", "pw/**/alarms", "pw/**/diagnosis"]),
            _rule("receive", "egress", ["put"], ["pw/**/win", "pw/**/alarms", "pw/**/diagnosis"]),
            _rule("publish", "ingress", ["put"], ["pw/**/alarms"]),
            _rule("presence", "ingress", ["declare_liveliness_subscriber", "liveliness_query"], ["pw/*/*/@alive"]),
            _rule("presence-receive", "egress", ["liveliness_token", "reply"], ["pw/*/*/@alive"]),
        ]
    if role == "diagnoser":
        return [_rule("publish", "ingress", ["put"], ["pw/*/*/diagnosis", "pw/*/*/alarms"])]
    raise ValueError(f"bus role must be edge, worker, api or diagnoser, not {role!r}")


def router_acl(identities: Iterable[tuple[str, str, str | None, str, str, str]]) -> dict:
    """The router's ``access_control`` block, deny by default.

    ``identities``: (role, certificate common name, user name or None, site, machine, keys). A
    subject matches a connection whose client certificate has that common name and, when a user
    name is given, that authenticated user too (both must match)."""
    rules: list[dict] = []
    subjects: list[dict] = []
    policies: list[dict] = []
    for role, cn, user, site, machine, keys in identities:
        mine = acl_rules(role, site=site, machine=machine, keys=keys)
        for r in mine:  # rule ids are unique across the router
            r["id"] = f"{cn}:{r['id']}"
        rules.extend(mine)
        subject = {"id": f"subject:{cn}", "cert_common_names": [cn]}
        if user is not None:
            subject["usernames"] = [user]
        subjects.append(subject)
        policies.append({"id": f"policy:{cn}", "rules": [r["id"] for r in mine], "subjects": [subject["id"]]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}
