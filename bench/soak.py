#!/usr/bin/env python3
"""Soak test of foresight-server: N planning sessions in TICK_MODE_TIMED at 10 Hz, each fed
human poses at 30 Hz, for T minutes; reports errors, tick latency percentiles and the server's
memory growth after warm-up, and exits 1 when the goals are missed (any error, or RSS growth of
5 % or more after warm-up).

It starts its own server (a temporary models directory with a toy model trained through the API
on a loopback port) unless --server names one (then --server-pid lets it read that server's RSS).
Tick latency is the server's own account of each delivered tick: TickTimings.queue (due until a
worker took it) + TickTimings.compute (the tick's work), s.

    FORESIGHT_PY_STUBS=build/python PYTHONPATH=client/python /usr/bin/python3 bench/soak.py \\
        --server-bin build/server/foresight-server --sessions 6 --minutes 10
"""

import argparse
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "client", "python"))

from foresight_client import Client, ForesightError, session_start, toy_library  # noqa: E402
from foresight_client import model_service_pb2  # noqa: E402


def rss_kib(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return 0


def percentile(values, q):
    if not values:
        return float("nan")
    s = sorted(values)
    return s[min(len(s) - 1, int(math.ceil(q * len(s))) - 1)]


class SessionLoad(threading.Thread):
    """One session: poses at `pose_hz` from the toy library's motions, ticks read as they come."""

    def __init__(self, client, index, args, stop, stats):
        super().__init__(daemon=True)
        self.client, self.index, self.args, self.stop, self.stats = client, index, args, stop, stats

    def run(self):
        _, trajectories = toy_library(per_class=3, postures=30)
        start = session_start("soak", tick_mode="timed", tick_period=1.0 / self.args.tick_hz,
                              seed=self.index + 1, label=f"soak {self.index}",
                              waypoints=self.args.waypoints, iterations=self.args.iterations)
        try:
            session = self.client.open_session(start)
        except ForesightError as e:
            self.stats.error(f"session {self.index} start: {e}")
            return
        reader = threading.Thread(target=self.read, args=(session,), daemon=True)
        reader.start()
        t0 = time.monotonic()
        n = 0
        try:
            while not self.stop.is_set():
                motion = trajectories[(n // 30) % len(trajectories)]
                session.send_pose(n / self.args.pose_hz, motion.postures[n % 30])
                n += 1
                delay = t0 + n / self.args.pose_hz - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            session.close(timeout=60)
        except (ForesightError, TimeoutError) as e:
            self.stats.error(f"session {self.index}: {e}")
        reader.join(10)
        self.stats.diagnostics(len(session.diagnostics))

    def read(self, session):
        try:
            while True:
                tick = session.read_tick(timeout=30)
                self.stats.tick(tick.timings.queue + tick.timings.compute, tick.skipped_ticks,
                                tick.overrun_ticks)
        except Exception as e:  # noqa: BLE001 - the end of the stream or a failure
            if not self.stop.is_set():
                self.stats.error(f"session {self.index} read: {e}")


class Stats:
    def __init__(self):
        self.lock = threading.Lock()
        self.latencies = []
        self.errors = []
        self.diagnostic_count = 0
        self.skipped = {}
        self.overruns = 0
        self.measuring = False

    def tick(self, latency, skipped, overruns):
        with self.lock:
            if self.measuring:
                self.latencies.append(latency)
            self.overruns = max(self.overruns, overruns)

    def error(self, what):
        with self.lock:
            self.errors.append(what)
        print("error:", what, file=sys.stderr)

    def diagnostics(self, n):
        with self.lock:
            self.diagnostic_count += n


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--server", help="HOST:PORT of a running server (default: start one)")
    p.add_argument("--server-pid", type=int, help="pid of --server, for its RSS")
    p.add_argument("--server-bin", default="build/server/foresight-server")
    p.add_argument("--sessions", type=int, default=6)
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--warmup", type=float, default=60.0, help="seconds before measuring")
    p.add_argument("--tick-hz", type=float, default=10.0)
    p.add_argument("--pose-hz", type=float, default=30.0)
    p.add_argument("--waypoints", type=int, default=24)
    p.add_argument("--iterations", type=int, default=5)
    args = p.parse_args()

    server = None
    tmp = None
    address, pid = args.server, args.server_pid
    if address is None:
        tmp = tempfile.TemporaryDirectory()
        models = os.path.join(tmp.name, "models")
        os.mkdir(models)
        port_file = os.path.join(tmp.name, "port")
        log = open(os.path.join(tmp.name, "server.log"), "wb")
        server = subprocess.Popen([args.server_bin, "--models", models, "--listen", "127.0.0.1:0",
                                   "--port-file", port_file, "--max-sessions",
                                   str(max(8, args.sessions)), "--log-level", "warn"],
                                  stdout=log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while not os.path.exists(port_file):
            if server.poll() is not None or time.monotonic() > deadline:
                print("error: the server did not start", file=sys.stderr)
                return 1
            time.sleep(0.05)
        with open(port_file) as f:
            address = "127.0.0.1:" + f.read().strip()
        pid = server.pid
    client = Client(address, timeout=120)
    client.wait_until_serving()
    if args.server is None:
        names, trajectories = toy_library()
        client.train_model(names, trajectories, model_id="soak",
                           options=model_service_pb2.TrainingOptions(
                               components=2, seed=5, samples_per_trajectory=30,
                               regression_samples=20, voxel_size=0.1, surface_step=0.05))

    stats = Stats()
    stop = threading.Event()
    loads = [SessionLoad(client, i, args, stop, stats) for i in range(args.sessions)]
    for load in loads:
        load.start()
    total = args.minutes * 60.0
    start = time.monotonic()
    rss = []  # (s since start, KiB) after warm-up
    next_report = start + 30
    while time.monotonic() - start < total:
        time.sleep(1.0)
        elapsed = time.monotonic() - start
        if elapsed >= args.warmup:
            with stats.lock:
                stats.measuring = True
            if pid:
                rss.append((elapsed, rss_kib(pid)))
        if time.monotonic() >= next_report:
            next_report += 30
            with stats.lock:
                n = len(stats.latencies)
            print(f"[{elapsed:6.0f} s] ticks measured {n}, errors {len(stats.errors)}, "
                  f"rss {rss[-1][1] if rss else 0} KiB", flush=True)
    stop.set()
    for load in loads:
        load.join(90)
    client.close()
    exit_code = None
    if server is not None:
        server.send_signal(signal.SIGTERM)
        exit_code = server.wait(timeout=30)
        if exit_code != 0:
            stats.error(f"server exited with {exit_code}")

    lat = stats.latencies
    growth = float("nan")
    if len(rss) >= 2:
        growth = 100.0 * (max(r for _, r in rss[-10:]) - rss[0][1]) / rss[0][1]
    print(f"sessions {args.sessions}, {args.tick_hz:g} Hz ticks, {args.pose_hz:g} Hz poses, "
          f"{args.minutes:g} min (warm-up {args.warmup:g} s)")
    print(f"errors {len(stats.errors)}, diagnostics {stats.diagnostic_count}, "
          f"max overrun_ticks {stats.overruns}")
    print(f"ticks measured {len(lat)} ({len(lat) / max(1e-9, total - args.warmup):.1f}/s), "
          f"latency p50 {1000 * percentile(lat, 0.5):.1f} ms, p99 {1000 * percentile(lat, 0.99):.1f} ms, "
          f"max {1000 * max(lat, default=float('nan')):.1f} ms")
    if rss:
        print(f"server RSS after warm-up {rss[0][1]} KiB, at the end {rss[-1][1]} KiB, "
              f"peak {max(r for _, r in rss)} KiB; growth {growth:.2f} %")
    ok = not stats.errors and (math.isnan(growth) or growth < 5.0) and lat
    print("soak:", "PASS" if ok else "FAIL")
    if tmp is not None:
        tmp.cleanup()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
