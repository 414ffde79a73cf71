#!/usr/bin/env python3
"""Run one whole TICK_MODE_CLIENT planning session against a Foresight server.

  PYTHONPATH=client/python FORESIGHT_PY_STUBS=build/python \\
      python3 client/python/examples/session.py --server 127.0.0.1:50051 --model toy
  ... --motion ../shared/data/mainprice2013/iros8-raw/motion_130.csv   # a recorded motion

Streams a human motion (a raw recording "t,dt,<DoF>..." CSV, or the toy library's first
"sideways" reach) pose by pose, asks for a tick every --period s of motion time, and prints per
tick the class posterior, the best task and the occupancy the client holds. Exit 0 when the
session ends cleanly, 1 on a server error.
"""

import argparse
import csv
import sys
from typing import List, Tuple

from foresight_client import DOF_NAMES, Client, ForesightError, session_start, toy_library


def load_motion(path: str) -> List[Tuple[float, List[float]]]:
    """(time, 12 DoF) rows of a raw recording: header "t,dt,<DoF names...>"."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header = [h.strip() for h in rows[0]]
    columns = [header.index(name) for name in DOF_NAMES]
    t = header.index("t")
    return [(float(r[t]), [float(r[c]) for c in columns]) for r in rows[1:] if r]


def toy_motion() -> List[Tuple[float, List[float]]]:
    _, trajectories = toy_library()
    reach = next(t for t in trajectories if t.class_index == 1)
    return list(zip(reach.times, reach.postures))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--server", default="127.0.0.1:50051", help="HOST:PORT")
    parser.add_argument("--model", required=True, help="model id (ModelService)")
    parser.add_argument("--scene", default="pr2_two_cups", help="scene id on the server")
    parser.add_argument("--motion", default="", help="raw motion CSV (default: a toy reach)")
    parser.add_argument("--period", type=float, default=0.1, help="tick period, s of motion time")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--waypoints", type=int, default=24)
    parser.add_argument("--iterations", type=int, default=5)
    parser.add_argument("--wait", type=float, default=30.0,
                        help="seconds to wait for the server to be SERVING")
    args = parser.parse_args()

    motion = load_motion(args.motion) if args.motion else toy_motion()
    start = session_start(args.model, scene_id=args.scene, tick_mode="client",
                          tick_period=args.period, seed=args.seed, label="examples/session.py",
                          waypoints=args.waypoints, iterations=args.iterations)
    try:
        with Client(args.server) as client:
            client.wait_until_serving("foresight.v1.PlanningService", timeout=args.wait)
            with client.open_session(start) as session:
                names = [c.name for c in session.started.model.classes]
                tasks = [t.name for t in session.started.tasks]
                print(f"session {session.session_id}: model {args.model} classes {names}, "
                      f"scene {session.started.scene_name}, tasks {tasks}")
                t0 = motion[0][0]
                end = motion[-1][0]
                next_pose = 0
                time = t0
                ticks = 0
                while True:
                    while next_pose < len(motion) and motion[next_pose][0] <= time:
                        session.send_pose(*motion[next_pose])
                        next_pose += 1
                    tick = session.tick(time)
                    ticks += 1
                    best = max(range(len(names)), key=lambda k: tick.class_probabilities[k])
                    plan = (f"{tick.best.task_name} ({len(tick.best.trajectory.points)} points)"
                            if tick.HasField("best") else "none")
                    kind = "keyframe" if tick.occupancy.keyframe else "delta"
                    print(f"tick {tick.tick:3d} t={tick.time:6.2f} s poses={tick.poses_received:3d} "
                          f"class={names[best]} p={tick.class_probabilities[best]:.3f} "
                          f"best={plan} occupancy={kind}:{len(tick.occupancy.voxel_indices)} "
                          f"held={len(session.occupancy.voxels)} "
                          f"compute={1000 * tick.timings.compute:.1f} ms")
                    if time >= end:
                        break
                    time = min(time + args.period, end)
                tree = client.get_occupancy(session.session_id)
                print(f"occupancy at tick {tree.tick}: {tree.voxel_count} voxels, "
                      f"{len(tree.octomap)} bytes of .bt")
                for d in session.diagnostics:
                    print(f"diagnostic seq={d.seq} code={d.code}: {d.message}", file=sys.stderr)
            print(f"session ended after {ticks} ticks")
    except ForesightError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
