"""End-to-end test of the Python client's TLS, mutual TLS and bearer-token options against a real
foresight-server started with --tls-cert/--tls-key/--tls-client-ca/--token-file. The certificates
are made by the openssl command in a temporary directory.

Run by ctest (python_client_e2e) with FORESIGHT_SERVER_BIN, FORESIGHT_PY_STUBS and PYTHONPATH set.
"""

import os
import subprocess
import sys
import tempfile
import unittest

import grpc

from foresight_client import Client, ForesightError

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _server import ServerProcess  # noqa: E402

ADMIN_TOKEN = "py-admin-0123456789abcdef"
PLAN_TOKEN = "py-plan-0123456789abcdef"


def _openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.PIPE)


def make_pki(d: str) -> dict:
    """A CA, a server certificate for localhost/127.0.0.1 and a client certificate (PEM paths)."""
    p = {name: os.path.join(d, name) for name in
         ("ca.pem", "ca.key", "server.pem", "server.key", "client.pem", "client.key")}
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
             "-nodes", "-days", "2", "-subj", "/CN=py test CA", "-keyout", p["ca.key"],
             "-out", p["ca.pem"])
    for leaf, subject, ext in (
            ("server", "localhost",
             "subjectAltName=DNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth\n"),
            ("client", "py-client", "extendedKeyUsage=clientAuth\n")):
        ext_file = os.path.join(d, leaf + ".ext")
        with open(ext_file, "w") as f:
            f.write(ext)
        csr = os.path.join(d, leaf + ".csr")
        _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
                 "-subj", "/CN=" + subject, "-keyout", p[leaf + ".key"], "-out", csr)
        _openssl("x509", "-req", "-days", "2", "-in", csr, "-CA", p["ca.pem"], "-CAkey",
                 p["ca.key"], "-CAcreateserial", "-CAserial", os.path.join(d, "ca.srl"),
                 "-extfile", ext_file, "-out", p[leaf + ".pem"])
    return p


class SecurityTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory()
        cls.pki = make_pki(cls.tmp.name)
        cls.tokens = os.path.join(cls.tmp.name, "tokens")
        with open(cls.tokens, "w") as f:
            f.write(f"admin ops {ADMIN_TOKEN}\nplan cell {PLAN_TOKEN}\n")
        os.chmod(cls.tokens, 0o600)
        cls.server = ServerProcess([
            "--tls-cert", cls.pki["server.pem"], "--tls-key", cls.pki["server.key"],
            "--tls-client-ca", cls.pki["ca.pem"], "--token-file", cls.tokens])

    @classmethod
    def tearDownClass(cls):
        cls.server.stop()
        cls.tmp.cleanup()

    def client(self, **kwargs) -> Client:
        tls = dict(ca=self.pki["ca.pem"], cert=self.pki["client.pem"], key=self.pki["client.key"],
                   timeout=20)
        tls.update(kwargs)
        return Client(self.server.address, **tls)

    def test_roles(self):
        with self.client(token=PLAN_TOKEN) as plan:
            plan.wait_until_serving()
            self.assertEqual(plan.list_models(), [])
            with self.assertRaises(ForesightError) as e:
                plan.delete_model("nope")
            self.assertEqual(e.exception.code, grpc.StatusCode.PERMISSION_DENIED)
        token_file = os.path.join(self.tmp.name, "admin.token")
        with open(token_file, "w") as f:
            f.write(ADMIN_TOKEN + "\n")
        with self.client(token_file=token_file) as admin:
            with self.assertRaises(ForesightError) as e:
                admin.delete_model("nope")
            self.assertEqual(e.exception.code, grpc.StatusCode.NOT_FOUND)
        with self.client() as anonymous:
            self.assertEqual(anonymous.health(), "SERVING")  # health needs no token
            with self.assertRaises(ForesightError) as e:
                anonymous.list_models()
            self.assertEqual(e.exception.code, grpc.StatusCode.UNAUTHENTICATED)

    def test_transport_is_checked(self):
        # Without a client certificate the mutual-TLS handshake fails.
        with self.client(cert=None, key=None, token=PLAN_TOKEN) as c:
            with self.assertRaises(ForesightError) as e:
                c.list_models()
            self.assertEqual(e.exception.code, grpc.StatusCode.UNAVAILABLE)
        with self.assertRaises(ValueError):
            Client("foresight.invalid:50051", token=PLAN_TOKEN)  # clear text beyond loopback
        with self.assertRaises(ValueError):
            Client(self.server.address, cert=self.pki["client.pem"])  # a key is missing


if __name__ == "__main__":
    unittest.main()
