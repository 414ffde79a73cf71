"""A real foresight-server process on a loopback port, for the end-to-end tests.

Run by ctest (python_client_e2e) with FORESIGHT_SERVER_BIN, FORESIGHT_PY_STUBS and PYTHONPATH set.
"""

import os
import signal
import subprocess
import tempfile
import time
from typing import List, Optional


class ServerProcess:
    """Starts foresight-server with an empty models directory on 127.0.0.1:<free port>; stop()
    sends SIGTERM and raises AssertionError unless the exit code is 0."""

    def __init__(self, extra_args: List[str] = (), models: Optional[str] = None):
        """`models`: a models directory to share (another server's), else a new empty one."""
        self.tmp = tempfile.TemporaryDirectory()
        self.models = models or os.path.join(self.tmp.name, "models")
        if models is None:
            os.mkdir(self.models)
        port_file = os.path.join(self.tmp.name, "port")
        self._log = open(os.path.join(self.tmp.name, "server.log"), "w+b")
        self.process = subprocess.Popen(
            [os.environ["FORESIGHT_SERVER_BIN"], "--models", self.models, "--listen",
             "127.0.0.1:0", "--port-file", port_file, *extra_args],
            stdout=self._log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while not os.path.exists(port_file):
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("foresight-server did not start: " + self.log())
            time.sleep(0.01)
        with open(port_file) as f:
            self.address = "127.0.0.1:" + f.read().strip()

    def log(self) -> str:
        self._log.flush()
        self._log.seek(0)
        return self._log.read().decode(errors="replace")

    def stop(self) -> None:
        self.process.send_signal(signal.SIGTERM)
        code = self.process.wait(timeout=60)
        log = self.log()
        self._log.close()
        self.tmp.cleanup()
        if code != 0:
            raise AssertionError(f"foresight-server exited with {code}:\n{log}")


class NginxProcess:
    """Debian's nginx (FORESIGHT_NGINX_BIN) with the shipped deploy/nginx configuration in front
    of `replicas` ("HOST:PORT" each) on a free loopback port; stop() kills it."""

    def __init__(self, replicas: List[str]):
        import re
        import socket
        root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(
            os.path.abspath(__file__)))))
        self.tmp = tempfile.TemporaryDirectory()
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        self.address = f"127.0.0.1:{port}"
        with open(os.path.join(root, "deploy/nginx/nginx.conf")) as f:
            conf = f.read()
        servers = "".join(f"        server {r} max_fails=1 fail_timeout=2s;\n" for r in replicas)
        conf = re.sub(r"( *server replica[0-9]+:50051[^\n]*\n)+", servers, conf, count=1)
        conf = conf.replace("listen 50051 http2;", f"listen {self.address} http2;")
        conf = conf.replace("include /etc/nginx/foresight/grpc-proxy.conf;",
                            f"include {root}/deploy/nginx/grpc-proxy.conf;")
        conf = conf.replace("pid /tmp/nginx.pid;",
                            f"pid {self.tmp.name}/nginx.pid;\ndaemon off;\nmaster_process off;")
        conf = conf.replace("http {\n", "http {\n" + "".join(
            f"    {k}_temp_path {self.tmp.name}/{k};\n"
            for k in ("client_body", "proxy", "fastcgi", "uwsgi", "scgi")), 1)
        path = os.path.join(self.tmp.name, "nginx.conf")
        with open(path, "w") as f:
            f.write(conf)
        self._log = open(os.path.join(self.tmp.name, "nginx.log"), "w+b")
        self.process = subprocess.Popen(
            [os.environ["FORESIGHT_NGINX_BIN"], "-p", self.tmp.name, "-c", path, "-e", "stderr"],
            stdout=self._log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 30
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
                break
            except OSError:
                if self.process.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError("nginx did not start")
                time.sleep(0.02)

    def stop(self) -> None:
        self.process.kill()
        self.process.wait(timeout=30)
        self._log.close()
        self.tmp.cleanup()

