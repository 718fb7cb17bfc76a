"""The run's TLS certificates: issued from a CA, each naming its holder in its common name.

With mutual TLS the router's access control binds every user to a certificate whose common
name (CN) is its user name (``access.access_control(..., certs=True)``): ``agent/G5``'s
subject requires both G5's password and a certificate of the run's CA with CN ``agent/G5``.
A CN is an X.509 ``DirectoryString``; ``issue`` writes it as a ``UTF8String``, which holds
every character of a user name (``/`` included; OpenSSL's ``-subj`` needs it escaped,
``/CN=agent\\/G5``). The hub of two linked routers holds ``access.hub_common_name(run)``.

``testbed router-config --tls-ca CA --tls-ca-key KEY`` issues them all (``issue_run``): one
certificate and key per user into ``OUT/tls/`` (``agent_G5.pem``, ``agent_G5.key``, the key
0600), and the router's own, with the listening host as its subject alternative name (what a
client checks the router by). A process given ``--tls-cert DIR --tls-key DIR`` picks its
own pair there (``bus.Tls.for_user``) and checks, before it connects, that its certificate
names its user (``common_name``): a mismatch is one clear line, not a session whose every
message the router refuses.

``cryptography`` is imported here only; the bus imports this module when TLS is used.
"""

from __future__ import annotations

import datetime
import ipaddress
from pathlib import Path

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from fedgrid.testbed.contracts.access import AccessError, write_private

VALID_DAYS = 30  # of an issued certificate
CN_MAX = 64  # characters of a common name (X.509's ub-common-name)


def cert_stem(user: str) -> str:
    """The file name (without ``.pem`` / ``.key``) of ``user``'s pair: ``agent_G5`` for ``agent/G5``."""
    return user.replace("/", "_")


def _read(path: Path, what: str) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise AccessError(f"cannot read {what} {path}: {exc.strerror}") from None


def load_cert(path: Path) -> x509.Certificate:
    try:
        return x509.load_pem_x509_certificate(_read(path, "certificate"))
    except ValueError:
        raise AccessError(f"{path} is not a PEM certificate") from None


def common_name(path: Path) -> str | None:
    """The (first) common name of a PEM certificate's subject, what Zenoh's access control
    reads (``cert_common_names``); None without one."""
    names = load_cert(path).subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(names[0].value) if names else None


def load_ca(ca_cert: Path, ca_key: Path):
    """(certificate, private key) of a CA; its key must not be encrypted."""
    cert = load_cert(ca_cert)
    try:
        key = serialization.load_pem_private_key(_read(ca_key, "CA key"), password=None)
    except TypeError:
        raise AccessError(f"{ca_key} is encrypted: give an unencrypted copy (kept 0600) for the issuing") from None
    except ValueError:
        raise AccessError(f"{ca_key} is not a PEM private key") from None
    if key.public_key().public_numbers() != cert.public_key().public_numbers():
        raise AccessError(f"{ca_key} is not the key of the CA {ca_cert}")
    constraints = cert.extensions.get_extension_for_class(x509.BasicConstraints).value \
        if any(isinstance(e.value, x509.BasicConstraints) for e in cert.extensions) else None
    if constraints is None or not constraints.ca:
        raise AccessError(f"{ca_cert} is not a CA certificate (no basicConstraints CA:TRUE)")
    return cert, key


def _alt_name(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host.strip("[]")))
    except ValueError:
        return x509.DNSName(host)


def issue(ca, cn: str, out: Path, stem: str, hosts: tuple[str, ...] = ()) -> tuple[Path, Path]:
    """A certificate of ``ca`` (``load_ca``'s pair) with common name ``cn`` (and ``hosts``
    as subject alternative names: a router's), for client and server use, and its new
    P-256 key: ``out/<stem>.pem`` and ``out/<stem>.key`` (0600)."""
    if not cn or len(cn) > CN_MAX:
        raise AccessError(f"common name {cn!r}: 1 to {CN_MAX} characters")
    ca_cert, ca_key = ca
    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.UTC)
    builder = (x509.CertificateBuilder()
               .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)]))
               .issuer_name(ca_cert.subject).public_key(key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(now - datetime.timedelta(hours=1))
               .not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
               .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
               .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                            data_encipherment=False, key_agreement=False, key_cert_sign=False,
                                            crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
               .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.CLIENT_AUTH, ExtendedKeyUsageOID.SERVER_AUTH]),
                              critical=False)
               .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
               .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False))
    if hosts:
        builder = builder.add_extension(x509.SubjectAlternativeName([_alt_name(h) for h in hosts]), critical=False)
    cert = builder.sign(ca_key, hashes.SHA256())
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    out.chmod(0o700)
    pem = out / f"{stem}.pem"
    pem.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    key_path = write_private(out / f"{stem}.key", key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()).decode())
    return pem, key_path


def check_cert(path: Path, cn: str, ca_cert: Path | None = None) -> None:
    """Refuse (``AccessError``, one line) a certificate whose common name is not ``cn``, or,
    given ``ca_cert``, that this CA did not issue."""
    got = common_name(path)
    if got != cn:
        raise AccessError(f"certificate {path} has common name {got!r}, not {cn!r}: with mutual TLS the router binds "
                          f"{cn!r} to a certificate naming it (testbed router-config --tls-ca-key issues them)")
    if ca_cert is not None:
        cert, ca = load_cert(path), load_cert(ca_cert)
        if cert.issuer != ca.subject:
            raise AccessError(f"certificate {path} was not issued by the CA {ca_cert}")
        try:
            cert.verify_directly_issued_by(ca)
        except (ValueError, TypeError, InvalidSignature):
            raise AccessError(f"certificate {path} was not issued by the CA {ca_cert}") from None
