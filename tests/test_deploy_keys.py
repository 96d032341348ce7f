"""`swarm deploy keys | revoke | rotate`: what lands in which bundle, and with which rights.

No processes here; tests/test_security.py puts the bundles on real links."""

import base64
import datetime
import json
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from swarm.tools.deploy.bundles import DeployError, processes, revoke, role_rules, rotate, write_keys

ENDPOINT = "tls/192.0.2.10:7447"


@pytest.fixture(scope="module")
def deployment(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("deploy") / "keys"
    write_keys(3, ENDPOINT, out, days=30)
    return out


def _cert(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_every_process_gets_a_bundle_of_its_own_and_nothing_else(deployment):
    names = [name for name, _, _ in processes(3)]
    assert sorted(p.name for p in (deployment / "hosts").iterdir()) == sorted(["router", *names])
    ca_key = (deployment / "ca" / "ca-key.pem").read_bytes()
    keys = {name: (deployment / "hosts" / name / "key.pem").read_bytes() for name in names}
    for name in names:
        bundle = deployment / "hosts" / name
        assert sorted(p.name for p in bundle.iterdir()) == ["ca.pem", "cert.pem", "key.pem", "zenoh.json5"]
        config = (bundle / "zenoh.json5").read_text()
        tls = json.loads(config)["transport"]["link"]["tls"]
        assert base64.b64decode(tls["connect_private_key_base64"]) == keys[name]
        trust = base64.b64decode(tls["root_ca_certificate_base64"])
        assert trust == (deployment / "hosts" / "router" / "ca.pem").read_bytes() == (bundle / "ca.pem").read_bytes()
        assert x509.load_pem_x509_certificate(trust).subject.rfc4514_string().startswith("CN=swarm issuer router")
        for other, key in keys.items():   # no one else's key, in any form, nor the CA's
            assert other == name or (key not in config.encode() and base64.b64encode(key).decode() not in config)
        for path in bundle.iterdir():
            assert ca_key not in path.read_bytes() and base64.b64encode(ca_key) not in path.read_bytes()
    router = deployment / "hosts" / "router"
    assert sorted(p.name for p in router.iterdir()) == ["ca.pem", "cert.pem", "clients.pem", "key.pem", "zenoh.json5"]


def test_secrets_are_for_their_owner_only(deployment):
    for path in [deployment, deployment / "ca", deployment / "hosts", *(deployment / "hosts").iterdir()]:
        assert _mode(path) == 0o700, path
    secret = [deployment / "ca" / "ca-key.pem", *(deployment / "hosts").glob("*/key.pem"),
              *(deployment / "hosts").glob("*/zenoh.json5")]
    assert len(secret) == 1 + 2 * (len(processes(3)) + 1)
    for path in secret:
        assert _mode(path) == 0o600, path


def test_certificates_name_the_process_and_carry_the_validity_asked_for(deployment):
    for name in ["world", "viewer", "robot-2"]:
        cert = _cert(deployment / "hosts" / name / "cert.pem")
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == name
        assert cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value == \
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.CLIENT_AUTH])
        lifetime = cert.not_valid_after_utc - cert.not_valid_before_utc
        assert abs(lifetime - datetime.timedelta(days=30, minutes=5)) < datetime.timedelta(seconds=5)
    router = _cert(deployment / "hosts" / "router" / "cert.pem")
    san = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert [str(ip) for ip in san.get_values_for_type(x509.IPAddress)] == ["192.0.2.10"]


def test_a_dns_router_gets_a_dns_name(tmp_path):
    write_keys(1, "tls/swarm-router.lan:7447", tmp_path / "keys")
    san = _cert(tmp_path / "keys" / "hosts" / "router" / "cert.pem").extensions.get_extension_for_class(
        x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["swarm-router.lan"]


def test_the_router_listens_on_tls_only_and_grants_each_common_name_its_role(deployment):
    config = json.loads((deployment / "hosts" / "router" / "zenoh.json5").read_text())
    link = config["transport"]["link"]
    assert link["protocols"] == ["tls"] and link["tls"]["enable_mtls"] is True
    assert config["listen"]["endpoints"] == [ENDPOINT] and "auth" not in config["transport"]
    acl = config["access_control"]
    assert acl["default_permission"] == "deny"
    assert {s["id"]: s["cert_common_names"] for s in acl["subjects"]} == {n: [n] for n, _, _ in processes(3)}
    rules = {r["id"]: r for r in acl["rules"]}
    for name, role, ident in processes(3):
        policy = next(p for p in acl["policies"] if p["subjects"] == [name])
        granted = [{k: rules[i][k] for k in ("flows", "messages", "key_exprs")} for i in policy["rules"]]
        assert granted == role_rules(role, ident, "swarm")
    trusted = base64.b64decode(link["tls"]["root_ca_certificate_base64"])
    issuers = x509.load_pem_x509_certificates(trusted)
    assert len(issuers) == len(processes(3))                # one issuer per process, not the root
    assert all(i.extensions.get_extension_for_class(x509.BasicConstraints).value.path_length == 0 for i in issuers)


def test_the_router_may_bind_elsewhere_than_the_address_it_is_reached_by(tmp_path):
    configs = write_keys(1, ENDPOINT, tmp_path / "keys", listen="tls/0.0.0.0:7447")
    assert json.loads(configs["router"].read_text())["listen"]["endpoints"] == ["tls/0.0.0.0:7447"]
    assert json.loads(configs["robot-0"].read_text())["connect"]["endpoints"] == [ENDPOINT]
    with pytest.raises(DeployError, match="same scheme"):
        write_keys(1, ENDPOINT, tmp_path / "other", listen="tcp/0.0.0.0:7447")


def test_plain_tcp_needs_the_flag_that_names_the_risk(tmp_path):
    with pytest.raises(DeployError, match="--insecure-plaintext"):
        write_keys(2, "tcp/127.0.0.1:7447", tmp_path / "refused")
    assert not (tmp_path / "refused").exists()
    cli = [sys.executable, "-m", "swarm.cli", "deploy", "keys", "--robots", "2", "--router", "tcp/127.0.0.1:7447"]
    refused = subprocess.run([*cli, "--out", str(tmp_path / "a")], capture_output=True, text=True)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1 and "Traceback" not in refused.stderr
    allowed = subprocess.run([*cli, "--out", str(tmp_path / "b"), "--insecure-plaintext"], capture_output=True,
                             text=True)
    assert allowed.returncode == 0 and "warning" in allowed.stderr and "plain TCP" in allowed.stderr
    robot = json.loads((tmp_path / "b" / "hosts" / "robot-1" / "zenoh.json5").read_text())
    assert robot["transport"]["auth"]["usrpwd"]["user"] == "robot-1"
    assert _mode(tmp_path / "b" / "hosts" / "router" / "credentials.txt") == 0o600


def test_revoke_and_rotate_touch_one_process_and_the_router(tmp_path):
    out = tmp_path / "keys"
    configs = write_keys(3, ENDPOINT, out)
    before = {name: path.read_bytes() for name, path in configs.items()}
    revoke(out, "robot-1")
    router = json.loads(configs["router"].read_text())
    assert "robot-1" not in {s["id"] for s in router["access_control"]["subjects"]}
    trusted = x509.load_pem_x509_certificates(base64.b64decode(
        router["transport"]["link"]["tls"]["root_ca_certificate_base64"]))
    assert "swarm issuer robot-1" not in {c.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value
                                          for c in trusted}
    rotate(out, "robot-0")
    after = {name: path.read_bytes() for name, path in configs.items() if path.exists()}
    assert [n for n in after if after[n] != before[n]] == ["router", "robot-0"]
    assert not configs["robot-1"].exists()
    with pytest.raises(DeployError, match="robot-7"):
        revoke(out, "robot-7")
    with pytest.raises(DeployError, match="no deployment"):
        rotate(tmp_path / "nothing", "robot-0")
    rotate(out, "robot-1")                                    # a new key re-admits a revoked robot
    before = {name: path.read_bytes() for name, path in configs.items()}
    rotate(out, "router")                                     # clients trust the router's new issuer only
    assert all(path.read_bytes() != before[name] for name, path in configs.items())
    assert base64.b64decode(json.loads(configs["robot-2"].read_text())["transport"]["link"]["tls"][
        "root_ca_certificate_base64"]) == (out / "hosts" / "router" / "ca.pem").read_bytes()
    assert configs["robot-1"].exists()
    assert "robot-1" in {s["id"] for s in json.loads(configs["router"].read_text())["access_control"]["subjects"]}
