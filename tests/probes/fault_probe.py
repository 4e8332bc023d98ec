"""Security and fault probe of issue 25: run as a script, not collected by pytest.

    python tests/probes/fault_probe.py --work /tmp/probe [--only GROUP ...] [--json out.json]

Every case runs in a child process (grouped; a group that does not answer within its timeout
counts every unreported case as a *hang*) and ends in one of these verdicts:

* ``ok``: a correct use was accepted (e.g. a genuine Ed25519 signature under a DER public key);
* ``named``: refused (or warned about) with a message naming the argument / field;
* ``unnamed``: refused, but the message names neither the argument nor the file;
* ``traceback``: an exception escaped (or the run ended with no message);
* ``silent``: an attack or mistake accepted without a word (a missing option counts here);
* ``hang``: no answer within the timeout.

The children get a 3 GiB address-space limit so unbounded reads fail fast.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import hashlib
import hmac
import io
import json
import os
import resource
import signal
import subprocess
import sys
import time
import traceback
import warnings
from pathlib import Path

HERE = Path(__file__).resolve()
PY = sys.executable
MSG_PREFIX = b"nmpc-gap.CalibrationCertificate.digest:"
VERDICTS = ("ok", "named", "unnamed", "traceback", "silent", "hang")
QUICK = ["--samples", "50", "--reference-samples", "300", "--top-k", "1", "--dense-check", "0",
         "--workers", "1", "--no-progress"]

# ---------------------------------------------------------------------------- setup (parent)


def setup(work: Path) -> None:
    """Two small calibrations (seeds 0 and 1), key files of every form, test families."""
    work.mkdir(parents=True, exist_ok=True)
    if not (work / "ready").exists():
        root, dest = str(HERE.parents[2]), str(work)
        code = (
            f"import sys; sys.path.insert(0, {root!r})\n"
            "from tests.calibration.test_certificate_integrity import KW\n"
            "from nmpc_gap.calibration import run_calibration\n"
            "for seed, d in ((0, 'cal'), (1, 'cal_b')):\n"
            f"    run_calibration(3, 50, 0.1, seed=seed, **KW).save({dest!r} + '/' + d, "
            "plot=False)\n"
        )
        subprocess.run([PY, "-c", code], check=True)
        (work / "ready").write_text("")
    from cryptography.hazmat.primitives import serialization as s
    from cryptography.hazmat.primitives.asymmetric import ed25519

    keys = work / "keys"
    keys.mkdir(exist_ok=True)
    if not (keys / "priv.pem").exists():
        priv = ed25519.Ed25519PrivateKey.generate()
        pub = priv.public_key()
        spki = (s.Encoding.PEM, s.PublicFormat.SubjectPublicKeyInfo)
        (keys / "priv.pem").write_bytes(priv.private_bytes(s.Encoding.PEM, s.PrivateFormat.PKCS8,
                                                           s.NoEncryption()))
        (keys / "priv.der").write_bytes(priv.private_bytes(s.Encoding.DER, s.PrivateFormat.PKCS8,
                                                           s.NoEncryption()))
        (keys / "priv.openssh").write_bytes(priv.private_bytes(
            s.Encoding.PEM, s.PrivateFormat.OpenSSH, s.NoEncryption()))
        (keys / "pub.pem").write_bytes(pub.public_bytes(*spki))
        (keys / "pub.der").write_bytes(pub.public_bytes(s.Encoding.DER,
                                                        s.PublicFormat.SubjectPublicKeyInfo))
        (keys / "pub.openssh").write_bytes(pub.public_bytes(s.Encoding.OpenSSH,
                                                            s.PublicFormat.OpenSSH) + b" probe\n")
        (keys / "pub.bompem").write_bytes(b"\xef\xbb\xbf" + pub.public_bytes(*spki))
        (keys / "pub.bagpem").write_bytes(b"Bag Attributes\n    localKeyID: 01 02 03\n"
                                          + pub.public_bytes(*spki))
        (keys / "hmac.hex").write_text("ab" * 32 + "\n")
    fams = work / "fams"
    fams.mkdir(exist_ok=True)
    (fams / "fam_syntax.py").write_text("def broken(:\n")
    (fams / "fam_raises.py").write_text("raise RuntimeError('family module fails on import')\n")
    (fams / "fam_identity.py").write_text(
        "from nmpc_gap.families import DoubleIntegratorObstacles\n"
        "class F(DoubleIntegratorObstacles):\n"
        "    def identity(self):\n"
        "        raise RuntimeError('identity fails')\n")
    (fams / "fam_exit.py").write_text(
        "from nmpc_gap.families import DoubleIntegratorObstacles\n"
        "class F(DoubleIntegratorObstacles):\n"
        "    def sample(self, rng):\n"
        "        raise SystemExit(3)\n")
    for name in ("fifo_cert.json", "fifo_key"):
        p = work / name
        if not p.exists():
            os.mkfifo(p)
    fg = work / "fifo_gaps"
    fg.mkdir(exist_ok=True)
    if not (fg / "gaps.npz").exists():
        os.mkfifo(fg / "gaps.npz")
    (fg / "certificate_np50.json").write_text((work / "cal" / "certificate_np50.json")
                                              .read_text())


# ---------------------------------------------------------------------------- helpers (child)


def W() -> Path:
    return Path(os.environ["PROBE_WORK"])


def cert_dict(which: str = "cal") -> dict:
    return json.loads((W() / which / "certificate_np50.json").read_text())


def write_cert(name: str, data: dict | str) -> Path:
    d = W() / "made" / name
    d.mkdir(parents=True, exist_ok=True)
    p = d / "certificate_np50.json"
    p.write_text(data if isinstance(data, str) else json.dumps(data, indent=2))
    return p


def forged_zero_bound(secret: bytes) -> dict:
    """The attack of finding 1: bound 0, digest recomputed, HMAC-signed with ``secret``."""
    from nmpc_gap.mpc.certificate import CalibrationCertificate

    d = cert_dict()
    d["signature"] = None
    cert = CalibrationCertificate.from_dict(d)
    cert = dataclasses.replace(cert, bound=0.0)
    out = cert.to_dict()
    mac = hmac.new(secret, MSG_PREFIX + cert.digest.encode(), hashlib.sha256).hexdigest()
    out["signature"] = {"scheme": "hmac-sha256", "key_id": "0" * 16, "value": mac}
    return out


def ed25519_signed(d: dict) -> dict:
    """``d`` genuinely signed with the probe's Ed25519 private key (digest recomputed)."""
    from cryptography.hazmat.primitives import serialization as s

    from nmpc_gap.mpc.certificate import CalibrationCertificate

    cert = CalibrationCertificate.from_dict({**d, "signature": None})
    priv = s.load_pem_private_key((W() / "keys" / "priv.pem").read_bytes(), None)
    out = cert.to_dict()
    out["signature"] = {"scheme": "ed25519", "key_id": "0" * 16,
                        "value": priv.sign(MSG_PREFIX + cert.digest.encode()).hex()}
    return out


def cli(argv: list[str], *, expect: str = "refuse", name: str = "",
        timeout_note: str = "") -> tuple[str, str]:
    """Run ``main(argv)`` in this process; verdict for a case expecting refuse / warn / ok."""
    from nmpc_gap.commands.main import main

    err, out = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            rc = main(argv)
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else 2
        if "unrecognized arguments" in err.getvalue():
            return "silent", "option absent: " + err.getvalue().strip().splitlines()[-1][:150]
        if not err.getvalue().strip():
            return "traceback", f"SystemExit({exc.code}) with no message"
    except BaseException as exc:  # noqa: BLE001
        return "traceback", f"{type(exc).__name__}: {str(exc)[:150]}"
    dt = time.perf_counter() - t0
    text = err.getvalue().strip()
    last = text.splitlines()[-1] if text else ""
    info = f"rc {rc} in {dt:.1f} s: {last[:200]}"
    if "Traceback" in text:
        return "traceback", info
    if expect == "ok":
        if rc == 0:
            return "ok", info
        return ("named" if name and name.lower() in text.lower() else "unnamed"), info
    if expect == "warn":
        if rc == 0:
            return ("named" if "warn" in text.lower() else "silent"), info
        return ("named" if rc == 2 else "traceback"), info
    if rc == 0:
        return "silent", info
    if rc in (1, 2) and last:
        return ("named" if (not name or name.lower() in text.lower()) else "unnamed"), info
    return "traceback", info


def call(fn, *, expect: str = "refuse", name: str = "") -> tuple[str, str]:
    """Run ``fn()``; a refusal is a ValueError / TypeError / OSError with a message."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            res = fn()
        except BaseException as exc:  # noqa: BLE001
            msg = f"{type(exc).__name__}: {str(exc)[:200]}"
            if isinstance(exc, TypeError) and "unexpected keyword" in str(exc):
                return "silent", "option absent: " + msg
            if isinstance(exc, (OverflowError, RecursionError, MemoryError, SystemExit,
                                KeyboardInterrupt, AttributeError, KeyError)) or \
                    not isinstance(exc, (ValueError, TypeError, OSError)):
                return "traceback", msg
            return ("named" if not name or name.lower() in str(exc).lower() else "unnamed"), msg
    ws = [str(w.message)[:150] for w in caught if "certificate" in str(w.message).lower()
          or "sign" in str(w.message).lower()]
    if expect == "ok":
        return "ok", f"accepted: {res!s:.100}"
    if expect == "warn":
        return ("named", "warned: " + ws[0]) if ws else ("silent", "no warning")
    return "silent", f"accepted: {res!s:.100}" + (f" (warned: {ws[0]})" if ws else "")


# ---------------------------------------------------------------------------- cases

def key_cases(form: str):
    """The 8 loaders of finding 1, with the public key in ``form`` as the verify key."""
    keyfile = W() / "keys" / f"pub.{'pem' if form == 'bytes' else form}"
    raw = keyfile.read_bytes()
    key = raw if form == "bytes" else str(keyfile)
    path = write_cert(f"forged_{form}", forged_zero_bound(raw))

    def cfg():
        from nmpc_gap.arena.waypoint import MPCConfig

        return MPCConfig.from_dict(json.loads(path.read_text())["config"]["mpc"])

    def obj():
        from nmpc_gap.mpc.certificate import CalibrationCertificate

        return CalibrationCertificate.from_dict(json.loads(path.read_text()))

    def from_json():
        from nmpc_gap.mpc.certificate import CalibrationCertificate
        return CalibrationCertificate.from_json(path, verify_key=key).bound

    def from_certificate():
        from nmpc_gap.arena.waypoint import PercentileMPC
        return PercentileMPC.from_certificate(path, verify_key=key).certificate.bound

    def attach_path():
        from nmpc_gap.arena.waypoint import PercentileMPC
        m = PercentileMPC(config=cfg())
        m.attach(path, verify_key=key)
        return m.certificate.bound

    def attach_object():
        from nmpc_gap.arena.waypoint import PercentileMPC
        m = PercentileMPC(config=cfg())
        m.attach(obj(), verify_key=key)
        return m.certificate.bound

    def validate_api():
        from nmpc_gap.calibration import validate
        return validate(path, 1, verify_key=key, progress=False, workers=1).bound

    def build_controller():
        from nmpc_gap.envs.simulation import build_controller as bc
        return bc(None, path, {}, verify_key=key).certificate.bound

    cases = [("from_json", lambda: call(from_json, name="key")),
             ("PercentileMPC.from_certificate", lambda: call(from_certificate, name="key")),
             ("PercentileMPC.attach(path)", lambda: call(attach_path, name="key")),
             ("PercentileMPC.attach(object)", lambda: call(attach_object, name="key")),
             ("validate()", lambda: call(validate_api, name="key")),
             ("envs.build_controller", lambda: call(build_controller, name="key"))]
    if form != "bytes":
        cases += [
            ("simulate --verify-key", lambda: cli(
                ["simulate", "--episodes", "1", "--max-steps", "2", "--certificate", str(path),
                 "--verify-key", key, "--no-progress"], name="key")),
            ("validate --verify-key", lambda: cli(
                ["validate", str(path), "--environments", "1", "--workers", "1",
                 "--no-progress", "--out", str(W() / "made" / f"v_{form}"),
                 "--verify-key", key], name="key"))]
    return [(f"key confusion {form}: {n}", f) for n, f in cases]


def sign_cases():
    k = W() / "keys"
    out = str(W() / "made" / "signout")

    def calib(key: str):
        return cli(["calibrate", "--environments", "1", *QUICK, "--out", out + key[-12:],
                    "--sign-key", key], name="key")

    def private(form: str):
        from nmpc_gap.mpc.signing import load_signing_key
        try:
            sk = load_signing_key(k / f"priv.{form}")
        except ValueError as exc:
            return "named", f"{type(exc).__name__}: {str(exc)[:150]}"
        return ("ok" if sk.scheme == "ed25519" and sk.can_sign else "silent"), \
            f"scheme {sk.scheme}"

    def der_public_verifies():
        from nmpc_gap.mpc.certificate import CalibrationCertificate
        p = write_cert("genuine_ed", ed25519_signed(cert_dict()))
        for form in ("der", "openssh", "bompem", "bagpem"):
            CalibrationCertificate.from_json(p, verify_key=str(k / f"pub.{form}"))
        return "verified with DER, OpenSSH, BOM-PEM and Bag-Attributes public keys"

    def raw_bytes_hmac():
        from nmpc_gap.mpc.signing import as_signing_key
        return as_signing_key(b"\x00" * 40).scheme

    def readme_key():
        from nmpc_gap.mpc.signing import load_signing_key
        return load_signing_key(HERE.parents[2] / "README.md").scheme

    return [
        ("--sign-key README.md", lambda: calib(str(HERE.parents[2] / "README.md"))),
        ("--sign-key public DER", lambda: calib(str(k / "pub.der"))),
        ("--sign-key public OpenSSH", lambda: calib(str(k / "pub.openssh"))),
        ("load_signing_key(README.md)", lambda: call(readme_key)),
        ("private DER key signs Ed25519", lambda: private("der")),
        ("private OpenSSH key signs Ed25519", lambda: private("openssh")),
        ("Ed25519 public DER/OpenSSH/BOM/Bag verify a genuine signature",
         lambda: call(der_public_verifies, expect="ok")),
        ("as_signing_key(arbitrary bytes) as HMAC", lambda: call(raw_bytes_hmac)),
    ]


def retuned() -> dict:
    """Finding 2: barrier_margin 0 and r_max 0.01, both hashes recomputed, unsigned."""
    import copy

    from nmpc_gap.mpc.certificate import CalibrationCertificate, config_hash

    cert = CalibrationCertificate.from_dict(cert_dict())
    config = copy.deepcopy(cert.config)
    config["mpc"]["barrier_margin"] = 0.0
    config["mpc"]["r_max"] = config["mpc"]["r_min"] + 0.01
    return dataclasses.replace(cert, config=config, config_hash=config_hash(config)).to_dict()


def trust_cases():
    k = W() / "keys"
    unsigned = W() / "cal" / "certificate_np50.json"

    def signed_path():
        return write_cert("signed_ed", ed25519_signed(cert_dict()))

    def fc(p, **kw):
        from nmpc_gap.arena.waypoint import PercentileMPC
        return lambda: PercentileMPC.from_certificate(p, **kw).config.barrier_margin

    def dup_bound():
        from nmpc_gap.mpc.certificate import CalibrationCertificate
        text = signed_path().read_text()
        text = text.replace("{", '{\n  "bound": 0.0,', 1)
        p = write_cert("dup_bound", text)
        return CalibrationCertificate.from_json(p, verify_key=str(k / "pub.pem")).bound

    ret = write_cert("retuned", retuned())
    sim = ["simulate", "--episodes", "1", "--max-steps", "2", "--no-progress", "--certificate"]
    return [
        ("from_certificate(unsigned) warns", lambda: call(fc(unsigned), expect="warn")),
        ("from_certificate(retuned unsigned: barrier_margin 0, r_max = r_min + 0.01) warns",
         lambda: call(fc(ret), expect="warn")),
        ("from_certificate(signed, no key) warns", lambda: call(fc(signed_path()),
                                                                expect="warn")),
        ("from_certificate(unsigned, require_signature=True) refused",
         lambda: call(fc(unsigned, require_signature=True), name="sign")),
        ("simulate --certificate unsigned warns", lambda: cli([*sim, str(ret)], expect="warn")),
        ("simulate --require-signature unsigned refused",
         lambda: cli([*sim, str(ret), "--require-signature"], name="sign")),
        ("duplicate 'bound' key placed first", lambda: call(dup_bound, name="bound")),
    ]


def huge_cases():
    from nmpc_gap.mpc.certificate import CalibrationCertificate

    d = cert_dict()
    text = json.dumps(d).replace(f'"bound": {json.dumps(d["bound"])}', '"bound": ' + "9" * 400)
    big = write_cert("huge_int", text)
    deep = write_cert("deep", json.dumps(d)[:-1] + ', "x": ' + "[" * 100_000 + "]" * 100_000
                      + "}")
    return [
        ("400-digit integer bound: from_json",
         lambda: call(lambda: CalibrationCertificate.from_json(big), name="bound")),
        ("400-digit integer bound: simulate",
         lambda: cli(["simulate", "--episodes", "1", "--certificate", str(big)], name="bound")),
        ("100000-deep JSON: from_json",
         lambda: call(lambda: CalibrationCertificate.from_json(deep), name="deep")),
        ("100000-deep JSON: validate CLI",
         lambda: cli(["validate", str(deep), "--environments", "1", "--workers", "1",
                      "--out", str(W() / "made" / "vdeep")], name="deep")),
    ]


def family_cases():
    cal = ["calibrate", "--environments", "1", *QUICK]
    return [(f"--family {m}", (lambda m=m: cli(
        [*cal, "--family", f"{m}:F", "--out", str(W() / "made" / f"f_{m}")], name="--family")))
        for m in ("fam_syntax", "fam_raises", "fam_identity")] + [
        ("--family whose sample raises SystemExit", lambda: cli(
            [*cal, "--family", "fam_exit:F", "--out", str(W() / "made" / "f_exit")],
            name="SystemExit"))]


def seed_cases():
    big = str(2**63)
    out = str(W() / "made" / "seed")
    return [
        ("calibrate --seed 2**63", lambda: cli(["calibrate", "--environments", "1", *QUICK,
                                                "--seed", big, "--out", out], name="--seed")),
        ("calibrate --seed 2**63 --resume", lambda: cli(
            ["calibrate", "--environments", "1", *QUICK, "--seed", big, "--out", out,
             "--resume"], name="--seed")),
        ("calibrate --seed -1", lambda: cli(["calibrate", "--environments", "1", *QUICK,
                                             "--seed", "-1", "--out", out], name="--seed")),
        ("validate --seed 2**63", lambda: cli(
            ["validate", str(W() / "cal" / "certificate_np50.json"), "--environments", "1",
             "--workers", "1", "--no-progress", "--seed", big, "--out", out + "v"],
            expect="ok", name="--seed")),
    ]


def single(name: str, fn):
    return lambda: [(name, fn)]


def fifo_cert():
    return cli(["simulate", "--episodes", "1", "--certificate", str(W() / "fifo_cert.json")],
               name="--certificate")


def fifo_verify():
    return cli(["simulate", "--episodes", "1", "--certificate",
                str(W() / "cal" / "certificate_np50.json"), "--verify-key",
                str(W() / "fifo_key")], name="--verify-key")


def fifo_sign():
    return cli(["calibrate", "--environments", "1", *QUICK, "--out",
                str(W() / "made" / "fifo_sign"), "--sign-key", str(W() / "fifo_key")],
               name="--sign-key")


def fifo_gaps():
    from nmpc_gap.mpc.certificate import CalibrationCertificate
    return call(lambda: CalibrationCertificate.from_json(
        W() / "fifo_gaps" / "certificate_np50.json"), name="gaps.npz")


def dev_zero_sign():
    return cli(["calibrate", "--environments", "1", *QUICK, "--out",
                str(W() / "made" / "zero_sign"), "--sign-key", "/dev/zero"], name="--sign-key")


def huge_environments():
    return cli(["calibrate", "--environments", "1000000000", *QUICK, "--out",
                str(W() / "made" / "huge_env")], name="--environments")


def huge_episodes():
    return cli(["simulate", "--episodes", str(10**12), "--max-steps", "2", "--no-progress"],
               name="--episodes")


def zero_gaps():
    return cli(["calibrate", "--environments", "1", "--seed", "4", "--workers", "1",
                "--no-progress", "--out", str(W() / "made" / "zero_gaps")], expect="ok")


def two_runs():
    from nmpc_gap.calibration import validate_many  # noqa: F401 - imported for the API check
    return cli(["validate", str(W() / "cal" / "certificate_np50.json"),
                str(W() / "cal_b" / "certificate_np50.json"), "--environments", "1",
                "--workers", "1", "--no-progress", "--out", str(W() / "made" / "two")],
               name="run")


def gif_episode_alone():
    return cli(["simulate", "--episodes", "1", "--max-steps", "2", "--no-progress",
                "--gif-episode", "0"], name="--gif")


def one_out_two_runs():
    """Finding 4: two calibrations into one --out at once."""
    out = W() / "made" / "same_out"
    argv = [PY, "-m", "nmpc_gap", "calibrate", "--environments", "4", *QUICK, "--out",
            str(out)]
    a = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    time.sleep(1.5)
    b = subprocess.Popen([*argv[:-2], "--seed", "1", "--out", str(out)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ra, rb = a.wait(120), b.wait(120)
    eb = b.stderr.read().decode().strip()
    info = f"rc {ra} / {rb}: {eb.splitlines()[-1][:150] if eb else ''}"
    if ra == 0 and rb == 0:
        return "silent", info
    if "Traceback" in eb:
        return "traceback", info
    return ("named" if rb == 2 and "--out" in eb else "unnamed"), info


def orphans(sig: int):
    """Finding 3: kill a pool calibration; are its workers alive 10 s later?"""
    tag = f"orphan{sig}"
    out = W() / "made" / tag
    env = {**os.environ}
    p = subprocess.Popen([PY, "-m", "nmpc_gap", "calibrate", "--environments", "200", *QUICK[:-3],
                          "--workers", "2", "--no-progress", "--out", str(out)],
                         env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True)
    deadline = time.time() + 40
    kids: list[int] = []
    while time.time() < deadline and len(kids) < 2:
        time.sleep(0.5)
        kids = children_of(p.pid)
    if len(kids) < 2:
        p.kill()
        return "traceback", f"pool never started ({kids})"
    time.sleep(1.0)
    os.kill(p.pid, sig)
    p.wait(30)
    time.sleep(10)
    alive = [k for k in kids if _alive(k)]
    for k in alive:
        with contextlib.suppress(ProcessLookupError):
            os.kill(k, signal.SIGKILL)
    name = signal.Signals(sig).name
    return ("silent", f"{name}: {len(alive)} of {len(kids)} workers alive 10 s later") if alive \
        else ("ok", f"{name}: no worker alive 10 s later")


def children_of(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-eo", "pid,ppid"], capture_output=True, text=True).stdout
    return [int(a) for a, b in (line.split() for line in out.splitlines()[1:]) if int(b) == pid]


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(") ")[1][0] != "Z"
    except OSError:
        return False


GROUPS = {
    **{f"keys-{f}": (lambda f=f: key_cases(f), 240) for f in
       ("der", "openssh", "bompem", "bagpem", "bytes")},
    "sign": (sign_cases, 180),
    "trust": (trust_cases, 120),
    "huge": (huge_cases, 60),
    "family": (family_cases, 120),
    "seed": (seed_cases, 120),
    "fifo-cert": (single("FIFO as --certificate", fifo_cert), 15),
    "fifo-verify": (single("FIFO as --verify-key", fifo_verify), 15),
    "fifo-sign": (single("FIFO as --sign-key", fifo_sign), 15),
    "fifo-gaps": (single("FIFO as gaps.npz beside a certificate", fifo_gaps), 15),
    "dev-zero": (single("--sign-key /dev/zero", dev_zero_sign), 30),
    "huge-env": (single("--environments 1000000000", huge_environments), 25),
    "huge-episodes": (single("simulate --episodes 10**12", huge_episodes), 20),
    "zero-gaps": (single("all-zero gaps: calibrate --environments 1 --seed 4", zero_gaps), 180),
    "two-runs": (single("validate certificates of two runs", two_runs), 120),
    "gif": (single("--gif-episode without --gif", gif_episode_alone), 60),
    "same-out": (single("two calibrations into one --out", one_out_two_runs), 200),
    "orphan-term": (single("SIGTERM of a pool calibration", lambda: orphans(signal.SIGTERM)), 90),
    "orphan-kill": (single("SIGKILL of a pool calibration", lambda: orphans(signal.SIGKILL)), 90),
}


def child(group: str) -> None:
    sys.path.insert(0, str(W() / "fams"))
    fn, _ = GROUPS[group]
    for name, case in fn():
        try:
            verdict, info = case()
        except BaseException as exc:  # noqa: BLE001 - the probe's own failure
            verdict, info = "traceback", f"probe: {type(exc).__name__}: {exc}"
            traceback.print_exc()
        print("PROBE " + json.dumps({"case": name, "verdict": verdict, "info": info}),
              flush=True)


def _limit() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (3 * 2**30, 3 * 2**30))


def run_group(group: str, work: Path) -> list[dict]:
    _, timeout = GROUPS[group]
    env = {**os.environ, "PROBE_WORK": str(work), "PYTHONPATH": str(work / "fams")}
    p = subprocess.Popen([PY, str(HERE), "--child", group, "--work", str(work)], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=_limit, start_new_session=True)
    try:
        out, err = p.communicate(timeout=timeout)
        hung = False
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, err = p.communicate()
        hung = True
    rows = [json.loads(line[6:]) for line in out.splitlines() if line.startswith("PROBE ")]
    if not rows or hung:
        done = {r["case"] for r in rows}
        names = [n for n, _ in _names(group)] if group.startswith(("keys", "sign", "trust",
                                                                  "huge", "family", "seed")) \
            else [None]
        for n in names:
            if n not in done:
                rows.append({"case": n or group, "verdict": "hang" if hung else "traceback",
                             "info": f"no answer in {timeout} s" if hung else err[-200:]})
    return rows


def _names(group: str):
    os.environ.setdefault("PROBE_WORK", "")
    try:
        return GROUPS[group][0]()
    except Exception:  # noqa: BLE001
        return [(group, None)]


AREAS = {"keys": "key confusion (5 forms x 6-8 loaders)", "sign": "signing keys",
         "trust": "trust policy / duplicate keys", "huge": "huge integer / deep JSON",
         "family": "--family errors / SystemExit", "seed": "seed range",
         "fifo": "FIFO / device files", "dev": "FIFO / device files",
         "huge-env": "sizes up front", "huge-episodes": "sizes up front",
         "zero": "all-zero-gaps plot", "two": "certificates of two runs", "gif": "lower (9)",
         "same": "one run per --out", "orphan": "orphaned workers"}


def _area(group: str) -> str:
    for prefix in sorted(AREAS, key=len, reverse=True):
        if group.startswith(prefix):
            return AREAS[prefix]
    return group


def table(before: list[dict], after: list[dict]) -> str:
    """Markdown table: per area, cases and verdict counts before -> after."""
    areas: dict[str, dict[str, list[int]]] = {}
    for k, rows in enumerate((before, after)):
        for r in rows:
            a = areas.setdefault(_area(r["group"]), {v: [0, 0] for v in ("cases", *VERDICTS)})
            a["cases"][k] += 1
            a[r["verdict"]][k] += 1
    cols = ("cases", *VERDICTS)
    out = ["| area | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    total = {c: [0, 0] for c in cols}
    for name, a in areas.items():
        out.append(f"| {name} | " + " | ".join(f"{a[c][0]} → {a[c][1]}" for c in cols) + " |")
        for c in cols:
            total[c][0] += a[c][0]
            total[c][1] += a[c][1]
    out.append("| **all** | " + " | ".join(f"**{total[c][0]} → {total[c][1]}**" for c in cols)
               + " |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--table", nargs=2, type=Path, default=None, metavar=("BEFORE", "AFTER"),
                    help="print the before/after table of two --json outputs and exit")
    ap.add_argument("--work", type=Path, default=None)
    ap.add_argument("--child", default=None)
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    if args.table:
        print(table(*(json.loads(p.read_text()) for p in args.table)))
        return
    if args.work is None:
        ap.error("--work is required")
    os.environ["PROBE_WORK"] = str(args.work)
    if args.child:
        child(args.child)
        return
    setup(args.work)
    rows = []
    for g in args.only or GROUPS:
        t0 = time.time()
        got = run_group(g, args.work)
        for r in got:
            r["group"] = g
            print(f"{r['verdict']:9s} {r['case']}: {r['info'][:160]}", flush=True)
        print(f"  [{g}: {time.time() - t0:.0f} s]", flush=True)
        rows += got
    counts = {v: sum(r["verdict"] == v for r in rows) for v in VERDICTS}
    print(f"\n{len(rows)} cases: " + ", ".join(f"{v} {n}" for v, n in counts.items()))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
