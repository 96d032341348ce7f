"""`swarm deploy keys | add | revoke | rotate`: what lands in which bundle, with which rights,
and that a deployment is never lost: refused, checked, built beside and swapped in.

No zenoh here; tests/test_security.py puts the bundles on real links."""

import base64
import datetime
import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from swarm.cli import main
from swarm.keys import Keys
from swarm.tools.deploy.bundles import (
    DeployError,
    Deployment,
    add,
    owned,
    processes,
    revoke,
    role_rules,
    rotate,
    write_keys,
)
from swarm.transport import rate_limits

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


# ---- a deployment is never lost ----

def snapshot(root: Path) -> dict[str, tuple]:
    """Every entry below root, and root's siblings: kind, mode, inode and contents (a
    link's target), so that "nothing changed" means byte for byte and file for file."""
    entries: dict[str, tuple] = {"..": tuple(sorted(p.name for p in root.parent.iterdir()))}
    for top, dirs, files in os.walk(root):
        for name in dirs + files:
            path = Path(top) / name
            st = path.lstat()
            content = os.readlink(path) if path.is_symlink() else path.read_bytes() if path.is_file() else None
            entries[str(path.relative_to(root))] = (stat.S_IFMT(st.st_mode), stat.S_IMODE(st.st_mode), st.st_ino,
                                                   content)
    return entries


def deploy(*argv: str) -> int:
    """`swarm deploy ARGV` in this process, through the console script's own main."""
    try:
        return main(["deploy", *argv])
    except SystemExit as e:   # argparse's usage errors
        assert isinstance(e.code, int), e.code
        return e.code


def refused(capsys, *argv: str) -> str:
    """`swarm deploy ARGV` exits 2 with one line; that line."""
    capsys.readouterr()
    code = deploy(*argv)
    err = capsys.readouterr().err
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, (argv, code, err)
    return err


def made(tmp_path: Path, robots: int = 3, *extra: str) -> Path:
    out = tmp_path / "keys"
    assert deploy("keys", "--robots", str(robots), "--router", ENDPOINT, "--out", str(out), *extra) == 0
    return out


def test_each_subcommand_has_its_own_required_arguments(tmp_path, capsys):
    out = str(tmp_path / "keys")
    assert deploy("keys", "--out", out) == 2
    assert "required: --robots, --router" in capsys.readouterr().err
    assert deploy("add", "--out", out) == 2 and "required: --robots" in capsys.readouterr().err
    assert deploy("revoke", "--out", out) == 2 and "required: NAME" in capsys.readouterr().err
    assert deploy("rotate", "robot-0") == 2 and "required: --out" in capsys.readouterr().err
    assert deploy("keys", "robot-0", "--robots", "1", "--router", ENDPOINT, "--out", out) == 2
    assert "unrecognized arguments: robot-0" in capsys.readouterr().err
    assert deploy("revoke", "robot-0", "--robots", "1", "--out", out) == 2
    assert not (tmp_path / "keys").exists()
    for action, own, foreign in [("keys", "--force", "NAME"), ("add", "--robots", "--router"),
                                 ("revoke", "NAME", "--days"), ("rotate", "--days", "--force")]:
        assert deploy(action, "--help") == 0
        usage = capsys.readouterr().out.split("\n\n")[0]
        assert own in usage and foreign not in usage, (action, usage)


def test_keys_on_a_deployment_refuses_and_changes_nothing_unless_forced(tmp_path, capsys):
    out = made(tmp_path)
    (out / "hosts" / "NOTES").write_text("which robot is on which host\n")
    before = snapshot(out)
    line = refused(capsys, "keys", "--robots", "3", "--router", ENDPOINT, "--out", str(out))
    assert "already holds a deployment" in line and "--force" in line
    assert snapshot(out) == before
    ca_key = (out / "ca" / "ca-key.pem").read_bytes()
    assert deploy("keys", "--robots", "2", "--router", ENDPOINT, "--out", str(out), "--force") == 0
    after = snapshot(out)
    assert after["hosts/NOTES"] == before["hosts/NOTES"]            # the same file, not a copy
    assert (out / "ca" / "ca-key.pem").read_bytes() != ca_key      # a new CA
    assert not (out / "hosts" / "robot-2").exists()                # the old third robot's bundle is gone
    assert after[".."] == before[".."]                             # nothing left beside it
    assert owned(Deployment(2, ENDPOINT), set()) == {rel for rel, e in after.items()
                                                      if e[0] == stat.S_IFREG} - {"hosts/NOTES"}


def test_keys_never_removes_a_file_it_did_not_write(tmp_path, capsys):
    out = made(tmp_path)
    mine = {"README": b"mine", "ca/backup-notes": b"offline copy on the USB stick",
            "hosts/robot-2/wiring.txt": b"robot 2: the red one", "extra/deep/file": b"x"}
    for rel, data in mine.items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_bytes(data)
    os.symlink("/etc/hostname", out / "hosts" / "a-link")
    before = snapshot(out)
    assert deploy("keys", "--robots", "1", "--router", ENDPOINT, "--out", str(out), "--force") == 0
    after = snapshot(out)
    for rel in [*mine, "hosts/a-link"]:
        assert after[rel] == before[rel], rel
    assert sorted(p.name for p in (out / "hosts" / "robot-2").iterdir()) == ["wiring.txt"]
    assert after[".."] == before[".."]
    # A file of the user's where the new deployment writes one: refused, nothing changed.
    stranger = tmp_path / "theirs"
    (stranger / "hosts" / "router").mkdir(parents=True)
    (stranger / "hosts" / "router" / "key.pem").write_bytes(b"someone else's key")
    before = snapshot(stranger)
    line = refused(capsys, "keys", "--robots", "1", "--router", ENDPOINT, "--out", str(stranger), "--force")
    assert "hosts/router/key.pem was not written by swarm deploy" in line
    assert snapshot(stranger) == before


BAD_KEYS = [
    ["--days", "1e9"], ["--days", "inf"], ["--days", "0"], ["--days", "nan"], ["--days", "-1"],
    ["--router", "tls/ü.example:7447"], ["--router", "tls/a b:7447"], ["--router", "tls/router:0"],
    ["--router", "tls/router:65536"], ["--router", "tls/router:"], ["--router", "tls/router:٣"],
    ["--router", "tls/router"], ["--router", "tls/:7447"], ["--router", "udp/router:7447"],
    ["--router", "tls/999.1.2.3:7447"], ["--router", "tls/[::zz]:7447"], ["--router", "tls/" + "a" * 300 + ":1"],
    ["--listen", "tcp/0.0.0.0:7447"], ["--listen", "tls/0.0.0.0:99999"], ["--rate-limit", "inf"],
    ["--rate-limit", "0"], ["--prefix", "swarm/*"], ["--prefix", "a//b"], ["--robots", "-1"],
    ["--robots", "100001"], ["--router", "tcp/127.0.0.1:7447"],
]


@pytest.mark.parametrize("bad", BAD_KEYS, ids=lambda bad: " ".join(bad))
def test_every_argument_is_checked_before_a_deployment_is_touched(tmp_path, capsys, bad):
    out = made(tmp_path)
    before = snapshot(out)
    argv = [x for kv in {"--robots": "3", "--router": ENDPOINT, **dict([bad])}.items() for x in kv]
    assert "already holds" not in refused(capsys, "keys", *argv, "--out", str(out))   # the argument is refused
    assert snapshot(out) == before
    refused(capsys, "keys", *argv, "--out", str(out), "--force")
    assert snapshot(out) == before
    fresh = tmp_path / "fresh"
    refused(capsys, "keys", *argv, "--out", str(fresh))
    assert not fresh.exists() and snapshot(out) == before


@pytest.mark.parametrize("argv", [["add", "--robots", "0"], ["add", "--robots", "1", "--days", "1e9"],
                                  ["add", "--robots", "9999"], ["rotate", "robot-0", "--days", "inf"],
                                  ["rotate", "robot-0", "--days", "0"], ["rotate", "robot-9"],
                                  ["revoke", "router"], ["revoke", "robot-٣"], ["revoke", "../ca"]],
                         ids=" ".join)
def test_add_rotate_and_revoke_check_their_arguments_first(tmp_path, capsys, argv):
    out = made(tmp_path, 3, "--robots", "3")
    before = snapshot(out)
    refused(capsys, *argv, "--out", str(out))
    assert snapshot(out) == before


MALFORMED = {
    "empty": b"", "truncated": b'{"robots": 2, "router": ', "a list": b"[]", "no router": b'{"robots": 2}',
    "a string count": b'{"robots": "2", "router": "tls/192.0.2.10:7447"}',
    "an unknown key": b'{"robots": 2, "router": "tls/192.0.2.10:7447", "admin": true}',
    "infinite days": b'{"robots": 2, "router": "tls/192.0.2.10:7447", "days": 1e400}',
    "a bad router": b'{"robots": 2, "router": "tls/\\u00fc.example:7447"}',
    "5000 digits": b'{"robots": ' + b"9" * 5000 + b', "router": "tls/192.0.2.10:7447"}',
    "nested": b"[" * 100_000 + b"]" * 100_000, "not UTF-8": b'{"robots": 2, "router": "\xff"}',
    "null robots": b'{"robots": null, "router": "tls/192.0.2.10:7447"}',
}


@pytest.mark.parametrize("what", MALFORMED)
def test_a_malformed_deploy_json_is_one_line_and_changes_nothing(tmp_path, capsys, what):
    out = made(tmp_path)
    (out / "deploy.json").unlink()
    (out / "deploy.json").write_bytes(MALFORMED[what])
    before = snapshot(out)
    for argv in (["revoke", "robot-1"], ["rotate", "robot-0"], ["rotate", "router"], ["add", "--robots", "1"],
                 ["keys", "--robots", "1", "--router", ENDPOINT, "--force"]):
        line = refused(capsys, *argv, "--out", str(out))
        assert "deploy.json" in line, line
        assert snapshot(out) == before


def test_a_failure_midway_leaves_the_old_deployment(tmp_path, capsys):
    """rotate robot-0 makes its new bundle, then cannot read robot-2's issuer for the
    router's trust list: the deployment in DIR is the one from before, whole."""
    out = made(tmp_path)
    (out / "ca" / "issuers" / "robot-2.pem").unlink()
    before = snapshot(out)
    line = refused(capsys, "rotate", "robot-0", "--out", str(out))
    assert "robot-2.pem is missing" in line
    assert snapshot(out) == before
    before = snapshot(out)
    refused(capsys, "add", "--robots", "2", "--out", str(out))
    assert snapshot(out) == before


@pytest.mark.parametrize("planted", ["deploy.json", "ca/revoked.json", "hosts/robot-0/cert.pem",
                                     "hosts/router/clients.pem"])
def test_no_file_is_written_through_a_link(tmp_path, capsys, planted):
    """A link planted where a public file goes: every command refuses it, and what it
    points to keeps its bytes and its mode."""
    out = made(tmp_path)
    victim = tmp_path / "victim"
    victim.write_bytes(b"nobody's deployment")
    victim.chmod(0o600)
    (out / planted).unlink()
    os.symlink(victim, out / planted)
    before = snapshot(out)
    for argv in (["revoke", "robot-1"], ["rotate", "router"], ["add", "--robots", "1"],
                 ["keys", "--robots", "3", "--router", ENDPOINT, "--force"]):
        refused(capsys, *argv, "--out", str(out))
        assert snapshot(out) == before
        assert victim.read_bytes() == b"nobody's deployment" and stat.S_IMODE(victim.stat().st_mode) == 0o600


def test_a_linked_bundle_directory_is_not_written_into(tmp_path, capsys):
    out = made(tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    os.symlink(elsewhere, out / "hosts" / "robot-3")    # where `add` would put robot 3's bundle
    before = snapshot(out)
    refused(capsys, "add", "--robots", "1", "--out", str(out))
    assert snapshot(out) == before and list(elsewhere.iterdir()) == []


@pytest.mark.skipif(os.geteuid() != 0, reason="only root can give a directory to another user")
def test_an_out_of_another_users_is_refused(tmp_path, capsys):
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    os.chown(theirs, 4242, 4242)
    line = refused(capsys, "keys", "--robots", "1", "--router", ENDPOINT, "--out", str(theirs))
    assert "belongs to user 4242" in line and list(theirs.iterdir()) == []
    out = made(tmp_path)
    os.chown(out, 4242, 4242)
    before = snapshot(out)
    for argv in (["add", "--robots", "1"], ["revoke", "robot-0"], ["rotate", "robot-0"]):
        assert "belongs to user 4242" in refused(capsys, *argv, "--out", str(out))
    assert snapshot(out) == before
    os.chown(out, 0, 0)
    os.chown(tmp_path, 4242, 4242)                                 # who owns the directory above may swap DIR
    before = snapshot(out)
    assert "belongs to user 4242" in refused(capsys, "add", "--robots", "1", "--out", str(out))
    assert snapshot(out) == before
    os.chown(tmp_path, 0, 0)
    os.chown(out / "hosts" / "robot-0" / "key.pem", 4242, 4242)   # a file of the tool's, now someone else's
    before = snapshot(out)
    assert "belongs to user 4242" in refused(capsys, "rotate", "robot-0", "--out", str(out))
    assert snapshot(out) == before


def test_a_linked_out_is_refused(tmp_path, capsys):
    out = made(tmp_path)
    os.symlink(out, tmp_path / "link")
    before = snapshot(out)
    assert "symbolic link" in refused(capsys, "add", "--robots", "1", "--out", str(tmp_path / "link"))
    assert snapshot(out) == before


def _bundles(out: Path) -> dict[str, dict]:
    return {name: {rel: e for rel, e in snapshot(out / "hosts" / name).items() if rel != ".."}
            for name in os.listdir(out / "hosts")}


@pytest.mark.parametrize("scheme", ["tls", "tcp"])
def test_add_admits_new_robots_and_leaves_every_other_bundle_identical(tmp_path, scheme):
    endpoint = f"{scheme}/192.0.2.10:7447"
    out = tmp_path / "keys"
    write_keys(2, endpoint, out, rate_limit=40.0, plaintext=scheme == "tcp")
    revoke(out, "robot-1")
    before = _bundles(out)
    assert deploy("add", "--robots", "2", "--out", str(out)) == 0
    after = _bundles(out)
    assert sorted(after) == sorted([*before, "robot-2", "robot-3"])
    for name in before:
        if name != "router":
            assert after[name] == before[name], name            # byte for byte, the same files
    deployment = Deployment(4, endpoint, rate_limit=40.0)
    assert json.loads((out / "deploy.json").read_text())["robots"] == 4
    router = json.loads((out / "hosts" / "router" / "zenoh.json5").read_text())
    acl = router["access_control"]
    assert {s["id"] for s in acl["subjects"]} == {n for n, _, _ in processes(4)} - {"robot-1"}   # still revoked
    rules = {r["id"]: r for r in acl["rules"]}
    for name in ("robot-2", "robot-3"):
        policy = next(p for p in acl["policies"] if p["subjects"] == [name])
        granted = [{k: rules[i][k] for k in ("flows", "messages", "key_exprs")} for i in policy["rules"]]
        assert granted == role_rules("robot", name[-1], "swarm")
    assert router["downsampling"] == rate_limits(Keys("swarm"), 4, 40.0)
    files = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()}
    assert files == owned(deployment, {"robot-1"})
    if scheme == "tls":
        trusted = x509.load_pem_x509_certificates(base64.b64decode(
            router["transport"]["link"]["tls"]["root_ca_certificate_base64"]))
        assert len(trusted) == len(processes(4)) - 1
        cert = _cert(out / "hosts" / "robot-3" / "cert.pem")
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "robot-3"
        assert _mode(out / "hosts" / "robot-3" / "key.pem") == 0o600
    else:
        names = (out / "hosts" / "router" / "credentials.txt").read_text().split()
        assert sorted(line.split(":")[0] for line in names) == sorted(set(deployment.names()) - {"robot-1"})


@pytest.mark.parametrize("scheme", ["tls", "tcp"])
def test_every_file_written_is_one_the_deployment_owns(tmp_path, scheme):
    """owned() is what a later command may replace and the only files it removes: it
    must be exactly what the commands write, after each of them."""
    out = tmp_path / "keys"
    write_keys(2, f"{scheme}/192.0.2.10:7447", out, plaintext=scheme == "tcp")

    def files() -> set[str]:
        return {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()}
    deployment = Deployment(2, f"{scheme}/192.0.2.10:7447")
    assert files() == owned(deployment, set())
    revoke(out, "world")
    assert files() == owned(deployment, {"world"})
    add(out, 1)
    assert files() == owned(Deployment(3, deployment.router), {"world"})
    rotate(out, "world")
    rotate(out, "router")
    assert files() == owned(Deployment(3, deployment.router), set())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keys"]    # no tree left beside it


def test_interrupted_midway_the_deployment_is_the_old_one_or_the_new_one_whole(tmp_path):
    """Ctrl-C while `keys --force` is making its bundles: DIR is exactly as before (or, if
    the signal came after the swap, the new deployment complete), and nothing is left beside it."""
    out = tmp_path / "keys"
    write_keys(2, ENDPOINT, out)
    before = snapshot(out)
    proc = subprocess.Popen([sys.executable, "-m", "swarm.cli", "deploy", "keys", "--robots", "200", "--router",
                             ENDPOINT, "--out", str(out), "--force"], stderr=subprocess.PIPE, text=True)
    try:
        while not list(tmp_path.glob(".keys.*/hosts/robot-3/zenoh.json5")) and proc.poll() is None:
            time.sleep(0.01)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert "Traceback" not in err, err
    files = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()}
    print(f"exit {proc.returncode}")
    if proc.returncode == 130:
        assert snapshot(out) == before
    else:
        assert proc.returncode == 0 and files == owned(Deployment(200, ENDPOINT), set())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keys"]


def test_without_an_atomic_exchange_two_renames_do_the_same(tmp_path, monkeypatch):
    """Where renameat2 is missing (not Linux, an old C library, a file system without
    RENAME_EXCHANGE) the fallback swaps with two renames; same result, nothing beside."""
    from swarm.tools.deploy import staging
    monkeypatch.setattr(staging, "_renameat2", lambda src, dst, flags: False)
    out = tmp_path / "keys"
    write_keys(2, ENDPOINT, out)
    (out / "NOTES").write_text("mine")
    robot_0 = _bundles(out)["robot-0"]
    add(out, 1)
    revoke(out, "robot-1")
    assert _bundles(out)["robot-0"] == robot_0 and (out / "NOTES").read_text() == "mine"
    files = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()}
    assert files == owned(Deployment(3, ENDPOINT), {"robot-1"}) | {"NOTES"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keys"]
