"""Security of a graph across hosts: TLS between host hubs and Zenoh access control.

Graph section::

    security:
      tls:                       # mutual TLS on every inter-host link (endpoints must be tls/...)
        ca: certs/ca.pem         # paths relative to the graph file; {host} is the host's name
        cert: certs/{host}.pem
        key: certs/{host}.key
      access_control: true       # each node may publish only its outputs and subscribe only its inputs
      allow:                     # extra keys per node (absolute keys; Zenoh key expressions)
        recorder-node: {subscribe: ["laundry/**"]}

Access control is Zenoh's own (``access_control`` config), derived from the graph:

- in every node's session: egress ``put`` allowed on the node's output keys and its own framework
  keys (``_health``, ``_log``, ``_ack``), egress ``declare_subscriber`` on its input keys, its liveliness
  token; everything else it would send is denied by Zenoh before it leaves the process;
- in every host hub (router) with TLS: what arrives from another host (identified by its
  certificate's common name = host name) may only be the outputs of that host's nodes.

``laundry certs GRAPH -o DIR`` makes a CA and one certificate per host (CN = host name, the
host's endpoint address as subject alternative name) with openssl, for tests and first set-ups.
"""

from __future__ import annotations

import ipaddress
import subprocess
from pathlib import Path
from typing import Any

from . import bus

SELF_KEYS = ("_health", "_log", "_ack")


def check_section(value: Any, hosts: dict, node_ids: set[str], err) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        err("'security' must be a mapping with tls, access_control, allow")
        return {}
    for k in value:
        if k not in ("tls", "access_control", "allow"):
            err(f"unknown field 'security.{k}' (known: tls, access_control, allow)")
    tls = value.get("tls")
    if tls is not None:
        if not isinstance(tls, dict) or set(tls) != {"ca", "cert", "key"}:
            err("'security.tls' needs exactly ca, cert and key (paths; {host} stands for the host name)")
        for name, h in hosts.items():
            if not h["endpoint"].startswith("tls/"):
                err(f"host {name!r}: security.tls is set, so its endpoint must be tls/ADDR:PORT")
    ac = value.get("access_control", False)
    if not isinstance(ac, bool):
        err("'security.access_control' must be true or false")
    allow = value.get("allow") or {}
    if not isinstance(allow, dict):
        err("'security.allow' must map node ids to {publish: [...], subscribe: [...]}")
        allow = {}
    for nid, a in allow.items():
        if nid not in node_ids:
            err(f"'security.allow' names missing node {nid!r}")
        if not isinstance(a, dict) or not set(a) <= {"publish", "subscribe"}:
            err(f"'security.allow.{nid}' must be {{publish: [keys], subscribe: [keys]}}")
    return value


def tls_paths(g, host: str) -> dict[str, str] | None:
    tls = (g.security or {}).get("tls")
    if not tls:
        return None
    base = Path(g.source).resolve().parent if g.source and not g.source.startswith("<") else Path.cwd()
    return {k: str((base / v.replace("{host}", host)).resolve()) for k, v in tls.items()}


def hub_overrides(g, host: str) -> dict[str, Any]:
    """Zenoh config paths for a host hub: TLS material and inter-host access control."""
    out: dict[str, Any] = {}
    paths = tls_paths(g, host)
    if paths:
        out.update({
            "transport/link/tls/root_ca_certificate": paths["ca"],
            "transport/link/tls/listen_certificate": paths["cert"],
            "transport/link/tls/listen_private_key": paths["key"],
            "transport/link/tls/connect_certificate": paths["cert"],
            "transport/link/tls/connect_private_key": paths["key"],
            "transport/link/tls/enable_mtls": True,
            "transport/link/tls/verify_name_on_connect": True,
        })
        if (g.security or {}).get("access_control"):
            out["access_control"] = _hub_acl(g, host)
    return out


def _node_keys(g, node_id: str) -> tuple[list[str], list[str]]:
    rn = g.resolved[node_id]
    outs = [p.key for p, _ in rn.outputs.values()]
    pub = outs + [bus.tap_key(k) for k in outs] + [f"{g.namespace}/{k}/{node_id}" for k in SELF_KEYS]
    sub = [p.key for p, _ in rn.inputs.values()]
    extra = ((g.security or {}).get("allow") or {}).get(node_id) or {}
    return pub + list(extra.get("publish", [])), sub + list(extra.get("subscribe", []))


def node_acl(g, node_id: str) -> dict[str, Any] | None:
    """The access_control config of one node's session, or None when the graph does not ask."""
    if not (g.security or {}).get("access_control"):
        return None
    pub, sub = _node_keys(g, node_id)
    rules = [
        {"id": "publish", "messages": ["put", "delete"], "flows": ["egress"], "permission": "allow",
         "key_exprs": pub},
        {"id": "live", "messages": ["liveliness_token"], "flows": ["egress"], "permission": "allow",
         "key_exprs": [bus.live_key(g.namespace, node_id)]},
        {"id": "control", "messages": ["reply", "query", "liveliness_query", "declare_liveliness_subscriber",
                                       "declare_queryable"],
         "flows": ["egress"], "permission": "allow", "key_exprs": ["**"]},
        {"id": "receive", "messages": ["put", "delete", "declare_subscriber", "liveliness_token",
                                       "declare_liveliness_subscriber", "query", "reply", "liveliness_query"],
         "flows": ["ingress"], "permission": "allow", "key_exprs": ["**"]},
    ]
    if sub:
        rules.append({"id": "subscribe", "messages": ["declare_subscriber"], "flows": ["egress"],
                      "permission": "allow", "key_exprs": sub})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": [{"id": "anyone"}],
            "policies": [{"rules": [r["id"] for r in rules], "subjects": ["anyone"]}]}


def _hub_acl(g, host: str) -> dict[str, Any]:
    rules, subjects, policies = [], [], []
    for name in g.hosts:
        keys = []
        for rn in g.resolved.values():
            if rn.decl.host == name:
                keys += _node_keys(g, rn.id)[0] + [bus.live_key(g.namespace, rn.id)]
        rid, sid = f"from-{name}", f"host-{name}"
        if name == host:
            continue
        rules.append({"id": rid, "messages": ["put", "delete", "liveliness_token"], "flows": ["ingress"],
                      "permission": "allow", "key_exprs": keys or [f"{g.namespace}/@none"]})
        subjects.append({"id": sid, "cert_common_names": [name]})
        policies.append({"rules": [rid], "subjects": [sid]})
    # Declarations, queries and everything on loopback (this host's own nodes) pass.
    rules.append({"id": "declarations", "messages": ["declare_subscriber", "declare_queryable",
                                                     "declare_liveliness_subscriber", "query", "reply",
                                                     "liveliness_query"],
                  "flows": ["ingress", "egress"], "permission": "allow", "key_exprs": ["**"]})
    rules.append({"id": "egress", "messages": ["put", "delete", "liveliness_token"], "flows": ["egress"],
                  "permission": "allow", "key_exprs": ["**"]})
    rules.append({"id": "local", "messages": ["put", "delete", "liveliness_token"], "flows": ["ingress"],
                  "permission": "allow", "key_exprs": ["**"]})
    subjects.append({"id": "anyone"})
    subjects.append({"id": "loopback", "link_protocols": ["tcp"]})
    policies.append({"rules": ["declarations", "egress"], "subjects": ["anyone"]})
    policies.append({"rules": ["local"], "subjects": ["loopback"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


# --- certificates --------------------------------------------------------------------------------


def _openssl(*args: str) -> None:
    r = subprocess.run(["openssl", *args], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"openssl {' '.join(args[:2])} failed: {r.stderr.strip()}")


def make_certs(g, out_dir: Path, days: int = 365) -> list[Path]:
    """A CA and, per host, a key and certificate (CN = host name, SAN = the endpoint's address)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    ca_key, ca = out_dir / "ca.key", out_dir / "ca.pem"
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-keyout", str(ca_key), "-out", str(ca), "-days", str(days), "-subj", f"/CN={g.name}-ca")
    made = [ca]
    for name, h in g.hosts.items():
        addr = h["endpoint"].split("/", 1)[1].rsplit(":", 1)[0].strip("[]")
        try:
            ipaddress.ip_address(addr)
            san = f"IP:{addr}"
        except ValueError:
            san = f"DNS:{addr}"
        key, csr, crt = out_dir / f"{name}.key", out_dir / f"{name}.csr", out_dir / f"{name}.pem"
        ext = out_dir / f"{name}.ext"
        ext.write_text(f"subjectAltName={san}\nextendedKeyUsage=serverAuth,clientAuth\n")
        _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", str(key),
                 "-out", str(csr), "-subj", f"/CN={name}")
        _openssl("x509", "-req", "-in", str(csr), "-CA", str(ca), "-CAkey", str(ca_key), "-CAcreateserial",
                 "-out", str(crt), "-days", str(days), "-extfile", str(ext))
        csr.unlink()
        ext.unlink()
        made.append(crt)
    return made
