#!/usr/bin/python3
"""Measures whether one client's heavy ticks delay another session's, in one run: a real-time
10 Hz session (`foresight replay --speed 1`, server-default planner) alone, and next to hostile
sessions that ask for every tick a client may (`--speed max`, back-to-back client ticks at the
server's tick-work cap: 50 waypoints x 50 iterations x 10 rollouts x the scene's 2 tasks = 50000),
interleaved round by round. Prints the 10 Hz session's tick latency (due -> update ready: the
server's TickTimings queue + compute) median and p99 of each, and the ratio loaded / alone; the goal is p99 within 2x.

  bench/fairness_bench.py [--build BUILD_DIR] [--rounds 10] [--hostile 1,2] [--planning-threads 2]

Tests never assert these figures (they are times of this machine); the e2e tests check the
mechanisms (PlanningE2e.SceneBuildsHoldNoPlanningWorker, WorkerPool.RunBatchLeavesReserved...).
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

from benchlib import free_port, percentile, synthetic_model, wait_port

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def replay_cmd(build, server, motion, out, extra):
    return [os.path.join(build, "client/foresight"), "replay", "--server", server, "--model",
            "bench", "--motion", motion, "--scene", "pr2_two_cups", "--scenes-dir",
            os.path.join(ROOT, "scenes"), "--out", out, "--no-report", "--quiet"] + extra


def tick_count(out):
    with open(os.path.join(out, "ticks.jsonl")) as f:
        return sum(1 for line in f if line.strip())


def latencies(out):
    """Each tick's latency from when it was due until its update was ready (the server's
    TickTimings queue + compute), s: what another session's load can add to."""
    with open(os.path.join(out, "ticks.jsonl")) as f:
        ticks = [json.loads(line)["tick"]["timings"] for line in f if line.strip()]
    return [t.get("queue", 0.0) + t.get("compute", 0.0) for t in ticks]


def victim_run(build, server, motion, out):
    """One real-time 10 Hz replay; its tick latencies, s."""
    subprocess.run(replay_cmd(build, server, motion, out,
                              ["--speed", "1", "--tick-period", "0.1", "--tail", "0.5"]),
                   check=True, stdout=subprocess.DEVNULL)
    return latencies(out)


def hostile_start(build, server, motion, out):
    """A client-ticked session at the work cap, ticking back to back until killed."""
    p = subprocess.Popen(replay_cmd(build, server, motion, out,
                                    ["--speed", "max", "--tick-period", "0.05", "--tail", "60",
                                     "--waypoints", "50", "--iterations", "50",
                                     "--rollouts", "10", "--resumes", "0"]),
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    return p


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--build", default=os.path.join(ROOT, "build"))
    parser.add_argument("--server-binary", default="",
                        help="foresight-server to measure (default: BUILD/server/foresight-server)")
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--hostile", default="1,2", help="hostile session counts to measure")
    parser.add_argument("--planning-threads", default="2")
    args = parser.parse_args()
    build = os.path.abspath(args.build)
    server_bin = args.server_binary or os.path.join(build, "server/foresight-server")
    fs = os.path.join(build, "client/foresight")
    tmp = tempfile.mkdtemp(prefix="foresight-fairness-bench-")
    models, motion = synthetic_model(fs, tmp)
    port = free_port()
    log = open(os.path.join(tmp, "server.log"), "w")
    server = subprocess.Popen(
        [server_bin, "--models", models, "--scenes", os.path.join(ROOT, "scenes"),
         "--listen", f"127.0.0.1:{port}", "--planning-threads", args.planning_threads,
         "--log-level", "warn"], stdout=log, stderr=log)
    address = f"127.0.0.1:{port}"
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start; "
          f"server {server_bin} --planning-threads {args.planning_threads}")
    try:
        wait_port(port)
        counts = [int(c) for c in args.hostile.split(",") if c]
        alone, loaded, hostile_ticks = [], {c: [] for c in counts}, {c: 0 for c in counts}
        victim_run(build, address, motion, os.path.join(tmp, "warmup"))
        for r in range(args.rounds):
            alone += victim_run(build, address, motion, os.path.join(tmp, f"alone-{r}"))
            for c in counts:
                hostiles = [hostile_start(build, address, motion, os.path.join(tmp, f"h-{r}-{c}-{i}"))
                            for i in range(c)]
                # Let every hostile session start and plan its first ticks.
                time.sleep(1.0)
                loaded[c] += victim_run(build, address, motion,
                                        os.path.join(tmp, f"loaded-{r}-{c}"))
                for i, p in enumerate(hostiles):
                    if p.poll() is not None:
                        raise RuntimeError(f"a hostile replay ended early ({p.returncode}): "
                                           f"{p.stderr.read()}")
                    p.kill()
                    p.wait()
                    try:
                        hostile_ticks[c] += tick_count(os.path.join(tmp, f"h-{r}-{c}-{i}"))
                    except OSError:
                        pass  # killed before it wrote ticks.jsonl
        solo_p99 = percentile(alone, 0.99)
        print(f"\n10 Hz session tick latency over {args.rounds} interleaved rounds "
              "(hostile: client ticks back to back at the 50000 tick-work cap)")
        print(f"{'next to':>16} {'ticks':>6} {'median ms':>10} {'p99 ms':>8} {'p99 / alone':>12}")
        print(f"{'nothing':>16} {len(alone):6d} {1e3 * statistics.median(alone):10.2f} "
              f"{1e3 * solo_p99:8.2f} {1.0:12.2f}")
        for c in counts:
            v = loaded[c]
            p99 = percentile(v, 0.99)
            print(f"{f'{c} hostile':>16} {len(v):6d} {1e3 * statistics.median(v):10.2f} "
                  f"{1e3 * p99:8.2f} {p99 / solo_p99:12.2f}")
        print("hostile ticks written: " +
              ", ".join(f"{c} hostile {hostile_ticks[c]}" for c in counts) +
              " (killed replays may leave none on disk)")
    finally:
        server.kill()
        server.wait()
    print(f"load average {os.getloadavg()[0]:.1f} at the end; logs in {tmp}")


if __name__ == "__main__":
    sys.exit(main())
