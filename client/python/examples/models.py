#!/usr/bin/env python3
"""Manage the models of a Foresight server from Python.

  PYTHONPATH=client/python FORESIGHT_PY_STUBS=build/python \\
      python3 client/python/examples/models.py --server 127.0.0.1:50051 list
  ... train-toy --id toy        # train a clearly synthetic two-class toy model over the RPC
  ... get toy | upload FILE.fsb [--id ID] | delete toy
"""

import argparse
import sys

from foresight_client import Client, ForesightError, model_service_pb2, toy_library


def describe(model) -> str:
    classes = ", ".join(f"{c.name} ({c.stats.trajectories_used} traj, {c.swept_voxels} voxels)"
                        for c in model.classes)
    g = model.grid
    return (f"{model.model_id}: {len(model.classes)} classes [{classes}], "
            f"{len(model.dof_names)} DoF, grid {g.nx}x{g.ny}x{g.nz} of {g.voxel_size} m, "
            f"{model.bundle_size} bytes, trained from {model.training.library!r}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--server", default="127.0.0.1:50051", help="HOST:PORT")
    parser.add_argument("--wait", type=float, default=30.0,
                        help="seconds to wait for the server to be SERVING")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list every model")
    get = sub.add_parser("get", help="describe one model")
    get.add_argument("model_id")
    upload = sub.add_parser("upload", help="upload a bundle file (.fsb)")
    upload.add_argument("file")
    upload.add_argument("--id", default="", help="model id (default: assigned by the server)")
    delete = sub.add_parser("delete", help="delete a model")
    delete.add_argument("model_id")
    train = sub.add_parser("train-toy", help="train a synthetic two-class toy model over the RPC")
    train.add_argument("--id", default="", help="model id (default: assigned by the server)")
    args = parser.parse_args()

    with Client(args.server) as client:
        try:
            client.wait_until_serving(timeout=args.wait)
            if args.command == "list":
                for m in client.list_models():
                    print(describe(m))
            elif args.command == "get":
                print(describe(client.get_model(args.model_id)))
            elif args.command == "upload":
                print(describe(client.upload_model_file(args.file, args.id)))
            elif args.command == "delete":
                client.delete_model(args.model_id)
                print(f"deleted {args.model_id}")
            elif args.command == "train-toy":
                names, trajectories = toy_library()
                options = model_service_pb2.TrainingOptions(
                    components=2, seed=1, samples_per_trajectory=30, regression_samples=20,
                    voxel_size=0.1, surface_step=0.05)
                model = client.train_model(
                    names, trajectories, model_id=args.id, options=options,
                    library_name="toy library (synthetic)", synthetic=True,
                    on_progress=lambda p: print(
                        f"  {model_service_pb2.TrainingStage.Name(p.stage)} "
                        f"{p.classes_done}/{p.classes_total}", file=sys.stderr))
                print(describe(model))
        except ForesightError as error:
            print(f"error: {error}", file=sys.stderr)
            for v in error.field_violations:
                print(f"  {v.field}: {v.description}", file=sys.stderr)
            return 1
        except TimeoutError as error:
            print(f"error: {error}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
