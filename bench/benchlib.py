"""What the Python benchmarks share: loopback ports, percentiles, and a synthetic model and motion
made with the `foresight` CLI (the repository's own data)."""

import os
import socket
import subprocess
import time


def free_port():
    """A TCP port free on 127.0.0.1 right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port, limit=60.0):
    """Waits until something accepts connections on 127.0.0.1:port, at most `limit` s."""
    end = time.time() + limit
    while time.time() < end:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.05)
    raise RuntimeError(f"nothing listens on port {port} after {limit} s")


def percentile(values, q):
    """The q-quantile (q in [0, 1]) of `values`, linearly interpolated; nan when empty."""
    v = sorted(values)
    if not v:
        return float("nan")
    pos = q * (len(v) - 1)
    lo = int(pos)
    hi = min(lo + 1, len(v) - 1)
    return v[lo] + (pos - lo) * (v[hi] - v[lo])


def synthetic_model(fs, tmp):
    """Trains model "bench" (4 synthetic classes, 6 trajectories each) into TMP/models and makes a
    held-out raw motion; returns (models directory, motion file). `fs`: the foresight CLI."""
    models = os.path.join(tmp, "models")
    os.makedirs(models)
    subprocess.run([fs, "synth", "--out", f"{tmp}/train", "--classes", "4", "--per-class", "6",
                    "--seed", "3"], check=True, stdout=subprocess.DEVNULL)
    subprocess.run([fs, "train", "--library", f"{tmp}/train/compound", "--out",
                    f"{models}/bench.fsb", "--seed", "1"], check=True, stdout=subprocess.DEVNULL)
    subprocess.run([fs, "synth", "--out", f"{tmp}/held", "--classes", "4", "--per-class", "1",
                    "--seed", "4"], check=True, stdout=subprocess.DEVNULL)
    return models, f"{tmp}/held/raw/motion_001.csv"
