#!/usr/bin/python3
"""Measures what a balancer in front of foresight-server costs and what it buys, in one run:

1. latency: the same client-ticked replay (a cheap planner, so the hop dominates) straight to a
   replica and through nginx (deploy/nginx), interleaved; per-tick latency median and p99 of each
   path and the difference;
2. capacity: how many real-time 10 Hz sessions (server-default planner) one replica direct and
   three replicas behind nginx hold with every session's p99 tick latency <= 50 ms (on one
   machine the three share its cores: the figure shows the balancer's cost, not a gain);
3. recovery: SIGKILL of the replica holding a real-time session to the first tick of the resumed
   session, as the replay sees it (kill -> stream break -> new session on another replica).

  bench/balancer_bench.py [--build BUILD_DIR] [--rounds 5] [--max-sessions 16] [--kills 5]

Needs Debian's nginx (scripts/install-deps.sh). Prints a table per part; tests never assert these.
"""

import argparse
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time

from benchlib import free_port, percentile, synthetic_model, wait_port

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class Cluster:
    """Replicas on one models directory and nginx in front, on loopback ports."""

    def __init__(self, build, tmp, models, replicas):
        self.build, self.tmp = build, tmp
        self.procs, self.ports = [], []
        for i in range(replicas):
            port = free_port()
            log = open(os.path.join(tmp, f"replica{i}.log"), "w")
            self.procs.append(subprocess.Popen(
                [os.path.join(build, "server/foresight-server"), "--models", models,
                 "--scenes", os.path.join(ROOT, "scenes"), "--listen", f"127.0.0.1:{port}",
                 "--max-sessions", "64", "--log-level", "info"], stdout=log, stderr=log))
            self.ports.append(port)
        for port in self.ports:
            wait_port(port)
        self.nginx_port = free_port()
        conf = open(os.path.join(ROOT, "deploy/nginx/nginx.conf")).read()
        servers = "".join(f"        server 127.0.0.1:{p} max_fails=1 fail_timeout=2s;\n"
                          for p in self.ports)
        conf = re.sub(r"( *server replica[0-9]+:50051[^\n]*\n)+", servers, conf, count=1)
        conf = conf.replace("listen 50051 http2;", f"listen 127.0.0.1:{self.nginx_port} http2;")
        conf = conf.replace("include /etc/nginx/foresight/grpc-proxy.conf;",
                            f"include {ROOT}/deploy/nginx/grpc-proxy.conf;")
        conf = conf.replace("pid /tmp/nginx.pid;",
                            f"pid {tmp}/nginx.pid;\ndaemon off;\nmaster_process off;")
        conf = conf.replace("access_log /dev/stdout;", "access_log off;")
        conf = conf.replace("http {\n", "http {\n" + "".join(
            f"    {k}_temp_path {tmp}/{k};\n"
            for k in ("client_body", "proxy", "fastcgi", "uwsgi", "scgi")), 1)
        path = os.path.join(tmp, "nginx.conf")
        with open(path, "w") as f:
            f.write(conf)
        log = open(os.path.join(tmp, "nginx.log"), "w")
        self.nginx = subprocess.Popen(["nginx", "-p", tmp, "-c", path, "-e", "stderr"],
                                      stdout=log, stderr=log)
        wait_port(self.nginx_port)

    def direct(self, i=0):
        return f"127.0.0.1:{self.ports[i]}"

    def balanced(self):
        return f"127.0.0.1:{self.nginx_port}"

    def stop(self):
        for p in self.procs + [self.nginx]:
            if p.poll() is None:
                p.kill()
                p.wait()


def replay_cmd(build, motion, server, out, extra):
    return [os.path.join(build, "client/foresight"), "replay", "--server", server, "--model",
            "bench", "--motion", motion, "--scene", "pr2_two_cups", "--scenes-dir",
            os.path.join(ROOT, "scenes"), "--out", out, "--no-report", "--quiet",
            "--tries", "20", "--backoff", "0.1"] + extra


def tick_latencies(out):
    with open(os.path.join(out, "ticks.jsonl")) as f:
        return [json.loads(line)["latency"] for line in f if line.strip()]


def part_latency(args, build, motion, tmp, cluster):
    cheap = ["--speed", "max", "--waypoints", "7", "--iterations", "1", "--rollouts", "1",
             "--tick-period", "0.05", "--tail", "2"]
    paths = {"direct": [], "nginx": []}
    for r in range(args.rounds):
        for name, server in (("direct", cluster.direct()), ("nginx", cluster.balanced())):
            out = os.path.join(tmp, f"lat-{name}-{r}")
            subprocess.run(replay_cmd(build, motion, server, out, cheap), check=True,
                           stdout=subprocess.DEVNULL)
            paths[name] += tick_latencies(out)
    print("\n1. per-tick latency, client-ticked replay, 1-iteration planner "
          f"({args.rounds} interleaved rounds each)")
    print(f"{'path':8} {'ticks':>6} {'median ms':>10} {'p99 ms':>8}")
    for name, values in paths.items():
        print(f"{name:8} {len(values):6d} {1e3 * statistics.median(values):10.3f} "
              f"{1e3 * percentile(values, 0.99):8.3f}")
    print(f"added by nginx: median {1e3 * (statistics.median(paths['nginx']) - statistics.median(paths['direct'])):.3f} ms, "
          f"p99 {1e3 * (percentile(paths['nginx'], 0.99) - percentile(paths['direct'], 0.99)):.3f} ms")


def fresh_latencies(out):
    """Latencies of the ticks that folded in a pose sent since the previous tick (in the tail
    after the last pose a timed tick's latency only grows with the time since that pose)."""
    with open(os.path.join(out, "ticks.jsonl")) as f:
        lines = [json.loads(line) for line in f if line.strip()]
    return [line["latency"] for line in lines
            if any("pose" in i for i in line["inputs"])]


def run_sessions(build, motion, server, n, tmp, tag):
    realtime = ["--speed", "1", "--tick-period", "0.1", "--tail", "0.3"]
    procs, outs = [], []
    for i in range(n):
        out = os.path.join(tmp, f"cap-{tag}-{n}-{i}")
        outs.append(out)
        procs.append(subprocess.Popen(replay_cmd(build, motion, server, out, realtime),
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    codes = [p.wait() for p in procs]
    latencies, late = [], 0
    for out, code in zip(outs, codes):
        if code != 0:
            return None, None, codes
        summary = json.load(open(os.path.join(out, "summary.json")))
        latencies += fresh_latencies(out)
        late += summary.get("skipped_ticks", 0) + summary.get("overrun_ticks", 0)
    return 1e3 * percentile(latencies, 0.99), late, codes


def part_capacity(args, build, motion, tmp, cluster):
    print("\n2. real-time 10 Hz sessions (server-default planner): p99 latency of the ticks that"
          " fold in a new pose, all sessions pooled (late = skipped + overrun ticks)")
    print(f"{'sessions':>8} {'1 replica direct':>18} {'3 replicas nginx':>18}")
    held = {"direct": 0, "nginx": 0}
    for n in range(2, args.max_sessions + 1, 2):
        row = []
        for name, server in (("direct", cluster.direct()), ("nginx", cluster.balanced())):
            worst, skipped, codes = run_sessions(build, motion, server, n, tmp, name)
            if worst is None:
                row.append(f"failed {codes}")
                continue
            if worst <= 50.0 and skipped == 0 and held[name] == n - 2:
                held[name] = n
            row.append(f"{worst:8.1f} ms ({skipped} late)")
        print(f"{n:8d} {row[0]:>18} {row[1]:>18}")
    print(f"held at p99 <= 50 ms: 1 replica {held['direct']}, 3 replicas behind nginx "
          f"{held['nginx']} (sessions, in steps of 2)")


def part_recovery(args, build, motion, tmp, models):
    print("\n3. SIGKILL of the replica holding a real-time session -> first tick of the resumed one")
    print(f"{'kill':>4} {'to break s':>10} {'to tick s':>10}")
    totals = []
    for k in range(args.kills):
        sub = tempfile.mkdtemp(dir=tmp)
        cluster = Cluster(build, sub, models, 3)
        try:
            out = os.path.join(sub, "replay")
            p = subprocess.Popen(replay_cmd(build, motion, cluster.balanced(), out,
                                            ["--speed", "1", "--tick-period", "0.1", "--tail", "4",
                                             "--waypoints", "12", "--iterations", "5"]),
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            broke = []

            def watch():
                for line in p.stderr:
                    if "resuming with" in line:
                        broke.append(time.time())

            t = threading.Thread(target=watch, daemon=True)
            t.start()
            time.sleep(2.0)
            holder = None
            for i in range(3):
                with open(os.path.join(sub, f"replica{i}.log")) as f:
                    if "event=session_started" in f.read():
                        holder = i
            if holder is None:
                print(f"{k:4d} no replica logged the session")
                p.kill()
                continue
            killed = time.time()
            cluster.procs[holder].send_signal(signal.SIGKILL)
            p.wait()
            t.join(5)
            summary = json.load(open(os.path.join(out, "summary.json")))
            if p.returncode != 0 or not broke or not summary.get("resume_first_tick_s"):
                print(f"{k:4d} replay exit {p.returncode}, no resume seen")
                continue
            to_break = broke[0] - killed
            total = to_break + summary["resume_first_tick_s"][0]
            totals.append(total)
            print(f"{k:4d} {to_break:10.3f} {total:10.3f}")
        finally:
            cluster.stop()
    if totals:
        print(f"median {statistics.median(totals):.3f} s, max {max(totals):.3f} s "
              f"over {len(totals)} kills")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--build", default=os.path.join(ROOT, "build"))
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--max-sessions", type=int, default=16)
    parser.add_argument("--kills", type=int, default=5)
    parser.add_argument("--parts", default="1,2,3")
    args = parser.parse_args()
    build = os.path.abspath(args.build)
    fs = os.path.join(build, "client/foresight")
    tmp = tempfile.mkdtemp(prefix="foresight-balancer-bench-")
    models, motion = synthetic_model(fs, tmp)
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start")
    parts = set(args.parts.split(","))
    if parts & {"1", "2"}:
        cluster = Cluster(build, tmp, models, 3)
        try:
            if "1" in parts:
                part_latency(args, build, motion, tmp, cluster)
            if "2" in parts:
                part_capacity(args, build, motion, tmp, cluster)
        finally:
            cluster.stop()
    if "3" in parts:
        part_recovery(args, build, motion, tmp, models)
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    sys.exit(main())
