#!/usr/bin/env python3
"""Writes the seed corpus of the fuzz targets (fuzz/corpus/<target>/) from this repository's own
code and synthetic data only: `foresight synth` motions, a small model trained on them by
`foresight train`, its swept volumes written as OctoMap files by `foresight inspect --octomap`,
the scenes of scenes/, and protobuf messages built with the generated Python stubs. Never from
recordings. Each seed is small; the first byte of a seed is the target's mode byte where the
target has one (see the fuzz/*_fuzzer.cc headers).

    FORESIGHT_PY_STUBS=build/python /usr/bin/python3 fuzz/make_corpus.py \\
        --foresight build/client/foresight --out fuzz/corpus
"""

import argparse
import glob
import json
import os
import shutil
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def varint(n: int) -> bytes:
    out = bytearray()
    while True:
        byte = n & 0x7F
        n >>= 7
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


def delimited(messages) -> bytes:
    """protobuf's writeDelimitedTo framing: a varint length before each message."""
    out = b""
    for m in messages:
        data = m.SerializeToString()
        out += varint(len(data)) + data
    return out


def write(out: str, target: str, name: str, data: bytes) -> None:
    d = os.path.join(out, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


def compound_seed(path: str, rows: int, trajectories: int) -> bytes:
    """The first `trajectories` trajectories of a 100-row compound file, each resampled to
    `rows` rows (index renumbered 0..rows-1), as the fuzz target reads with that row count."""
    with open(path) as f:
        lines = [line.strip().split(",") for line in f if line.strip()]
    text = ""
    for t in range(trajectories):
        block = lines[100 * t:100 * (t + 1)]
        for i in range(rows):
            cols = block[(i * (len(block) - 1)) // (rows - 1)]
            text += ",".join([str(i)] + cols[1:]) + "\n"
    return text.encode()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--foresight", required=True, help="the foresight binary")
    parser.add_argument("--out", default=os.path.join(HERE, "corpus"))
    args = parser.parse_args()
    sys.path.insert(0, os.path.join(ROOT, "client", "python"))
    from foresight_client import _stubs  # noqa: E402  (needs FORESIGHT_PY_STUBS)
    mpb = _stubs.model_service_pb2
    ppb = _stubs.planning_service_pb2

    tmp = tempfile.mkdtemp()
    try:
        lib = os.path.join(tmp, "lib")
        subprocess.run([args.foresight, "synth", "--out", lib, "--classes", "2", "--per-class",
                        "4", "--seed", "3"], check=True, stdout=subprocess.DEVNULL)
        compound = os.path.join(lib, "compound", "compound_0.csv")
        # Mode byte of motion_library_fuzzer: bit 0 raw, bit 1 strict, rows = 2 + (b >> 2) % 16.
        for rows, strict in ((10, 0), (17, 2)):
            mode = ((rows - 2) << 2) | strict
            write(args.out, "motion_library", f"compound_{rows}rows",
                  bytes([mode]) + compound_seed(compound, rows, 2))
        raw_files = sorted(glob.glob(os.path.join(lib, "raw", "*", "*.csv")) +
                           glob.glob(os.path.join(lib, "raw", "*.csv")))
        raw = next(p for p in raw_files if not p.endswith("labels.csv"))
        with open(raw, "rb") as f:
            raw_lines = f.read().split(b"\n")
        write(args.out, "motion_library", "raw_40frames", b"\x01" + b"\n".join(raw_lines[:41]))

        # Mode byte of keypoints_fuzzer: bit 0 clear a joint-map file, set a keypoint recording.
        write(args.out, "keypoints", "joint_map_lab", b"\x00" + json.dumps({
            "name": "lab_mocap",
            "joints": [{"name": "RSHO", "landmark": "right_shoulder"},
                       {"name": "RELB", "landmark": "right_elbow", "weight": 0.5},
                       {"name": "RWRA", "landmark": "right_wrist"},
                       {"name": "STRN", "landmark": "chest"},
                       {"name": "LELB", "landmark": None}, {"name": "LWRA"}]}).encode())
        landmarks = ["pelvis", "mid_hip", "right_hip", "left_hip", "lumbar", "chest", "neck_base",
                     "neck", "head", "right_clavicle", "left_clavicle", "right_shoulder",
                     "left_shoulder", "right_elbow", "right_wrist", "right_palm", "right_hand"]
        write(args.out, "keypoints", "joint_map_every_landmark", b"\x00" + json.dumps({
            "name": "every.landmark-1",
            "joints": [{"name": f"J{i}", "landmark": n, "weight": 0.25 + i}
                       for i, n in enumerate(landmarks)]}).encode())
        for joint_set, frames in (("azure_kinect", 12), ("body_25", 20)):
            kp = os.path.join(tmp, "kp-" + joint_set)
            subprocess.run([args.foresight, "synth", "--out", kp, "--classes", "2", "--per-class",
                            "1", "--seed", "5", "--keypoints", joint_set, "--keypoint-noise",
                            "0.01", "--keypoint-dropout", "0.1"],
                           check=True, stdout=subprocess.DEVNULL)
            kp_files = sorted(p for p in glob.glob(os.path.join(kp, "keypoints", "**", "*.csv"),
                                                   recursive=True)
                              if not p.endswith("labels.csv"))
            with open(kp_files[0], "rb") as f:
                kp_lines = f.read().split(b"\n")
            write(args.out, "keypoints", f"{joint_set}_{frames}frames",
                  b"\x01" + b"\n".join(kp_lines[:frames + 1]))

        bundle_path = os.path.join(tmp, "tiny.fsb")
        subprocess.run([args.foresight, "train", "--library", os.path.join(lib, "compound"),
                        "--out", bundle_path, "--components", "2", "--seed", "1",
                        "--voxel-size", "0.2", "--surface-step", "0.1", "--hand-weight", "0",
                        "--no-calibrate", "--threads", "1"],
                       check=True, stdout=subprocess.DEVNULL)
        with open(bundle_path, "rb") as f:
            bundle = f.read()
        write(args.out, "bundle", "tiny_payload", b"\x00" + bundle[24:])
        write(args.out, "bundle", "tiny_file", b"\x01" + bundle)
        write(args.out, "upload_request", "tiny",
              mpb.UploadModelRequest(model_id="tiny", bundle=bundle).SerializeToString())
        write(args.out, "upload_request", "junk_no_id",
              mpb.UploadModelRequest(bundle=b"FSBUNDLE\x01\x00\x00\x00").SerializeToString())

        # Mode byte of octree_fuzzer: bit 0 picks .ot over .bt.
        for fmt, mode in (("bt", b"\x00"), ("ot", b"\x01")):
            octo = os.path.join(tmp, "octo-" + fmt)
            os.makedirs(octo)
            subprocess.run([args.foresight, "inspect", bundle_path, "--octomap", octo,
                            "--format", fmt], check=True, stdout=subprocess.DEVNULL)
            path = sorted(glob.glob(os.path.join(octo, "*." + fmt)))[0]
            with open(path, "rb") as f:
                write(args.out, "octree", "swept." + fmt, mode + f.read())

        for scene in sorted(glob.glob(os.path.join(ROOT, "scenes", "*.json"))):
            with open(scene, "rb") as f:
                write(args.out, "scene", os.path.basename(scene), f.read())

        rest = [-0.18, -1.83, 0.76, 1.25, 0.1, 0.03, 0.0, 1.33, -0.18, -0.37, 0.1, 0.4]
        start = ppb.SessionStart(model_id="tiny", scene_id="pr2_two_cups",
                                 tick_mode=ppb.TICK_MODE_CLIENT, tick_period=0.1, seed=7,
                                 execution=ppb.EXECUTION_MODE_REPORTED, label="fuzz seed")
        start.planner.waypoints = 16
        start.planner.iterations = 3
        with open(os.path.join(ROOT, "scenes", "pr2_two_cups.json")) as f:
            inline = ppb.SessionStart(model_id="tiny", scene_json=f.read())
        state = ppb.SessionRequest(seq=3)
        state.robot_state.positions.extend([0.1] * 7)
        write(args.out, "session_request", "start_pose_state_tick", delimited([
            ppb.SessionRequest(seq=1, start=start),
            ppb.SessionRequest(seq=2, pose=ppb.HumanPose(time=0.0, positions=rest)),
            state,
            ppb.SessionRequest(seq=4, tick=ppb.TickRequest(time=0.1)),
            ppb.SessionRequest(seq=5, keyframe=ppb.KeyframeRequest()),
        ]))
        write(args.out, "session_request", "inline_scene",
              delimited([ppb.SessionRequest(start=inline)]))

        train_start = mpb.TrainModelStart(model_id="t", class_names=["a", "b"],
                                          library_name="fuzz seed", synthetic=True)
        train_start.options.components = 2
        messages = [mpb.TrainModelRequest(start=train_start)]
        for c in range(2):
            for n in range(2):
                t = mpb.TrainingTrajectory(class_index=c, source=f"seed_{c}_{n}")
                for i in range(4):
                    q = list(rest)
                    q[7] -= 0.2 * i
                    q[8] += (0.1 if c == 0 else -0.1) * i + 0.01 * n
                    t.positions.extend(q)
                    t.times.append(0.04 * i)
                messages.append(mpb.TrainModelRequest(trajectory=t))
        write(args.out, "train_request", "two_classes", delimited(messages))
    finally:
        shutil.rmtree(tmp)
    return 0


if __name__ == "__main__":
    sys.exit(main())
