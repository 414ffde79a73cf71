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
