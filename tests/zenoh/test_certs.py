"""Writes a test CA and a certificate for localhost/127.0.0.1 (trustme) into DIR:
ca.pem, cert.pem (the chain), key.pem. Used by gateway/tests/zenoh_interop.rs.

    python test_certs.py DIR"""

import pathlib
import sys

import trustme

out = pathlib.Path(sys.argv[1])
ca = trustme.CA()
cert = ca.issue_cert("localhost", "127.0.0.1")
ca.cert_pem.write_to_path(out / "ca.pem")
cert.private_key_pem.write_to_path(out / "key.pem")
with open(out / "cert.pem", "wb") as f:
    for pem in cert.cert_chain_pems:
        f.write(pem.bytes())
