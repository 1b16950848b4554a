"""Writes a test CA and a certificate for localhost/127.0.0.1 (trustme) into DIR:
ca.pem, cert.pem (the chain), key.pem, and a client certificate of the same CA
(client.pem, client-key.pem: an operator station's, for mTLS). Used by
gateway/tests/zenoh_interop.rs and gateway/tests/https.rs.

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
client = ca.issue_cert("operator@ugv.test")
client.private_key_pem.write_to_path(out / "client-key.pem")
with open(out / "client.pem", "wb") as f:
    for pem in client.cert_chain_pems:
        f.write(pem.bytes())
