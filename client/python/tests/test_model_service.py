"""End-to-end test of the Python client against a real foresight-server process.

Run by ctest (python_client_e2e) with FORESIGHT_SERVER_BIN, FORESIGHT_PY_STUBS and PYTHONPATH
set; starts the server on a loopback port of its choosing and stops it with SIGTERM.
"""

import os
import subprocess
import sys
import unittest

import grpc

from foresight_client import Client, DOF_NAMES, ForesightError, model_service_pb2, toy_library

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _server import ServerProcess  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
EXAMPLE = os.path.join(HERE, "..", "examples", "models.py")


def small_options():
    return model_service_pb2.TrainingOptions(components=2, seed=5, samples_per_trajectory=30,
                                             regression_samples=20, voxel_size=0.1,
                                             surface_step=0.05)


class ModelServiceTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.server = ServerProcess()
        cls.models = cls.server.models
        cls.address = cls.server.address
        cls.client = Client(cls.address)
        cls.client.wait_until_serving("foresight.v1.ModelService")

    @classmethod
    def tearDownClass(cls):
        cls.client.close()
        cls.server.stop()

    def test_train_list_get_upload_delete(self):
        names, trajectories = toy_library()
        seen = []
        model = self.client.train_model(names, trajectories, model_id="py-toy",
                                        options=small_options(), library_name="python toy",
                                        synthetic=True, on_progress=seen.append)
        self.assertEqual(model.model_id, "py-toy")
        self.assertEqual([c.name for c in model.classes], ["forward", "sideways"])
        self.assertEqual(tuple(model.dof_names), DOF_NAMES)
        self.assertEqual([c.stats.trajectories_used for c in model.classes], [5, 5])
        self.assertEqual(seen[0].stage, model_service_pb2.TRAINING_STAGE_RECEIVING)
        self.assertIn("py-toy", [m.model_id for m in self.client.list_models()])
        self.assertEqual(self.client.get_model("py-toy"), model)

        path = os.path.join(self.models, "py-toy.fsb")
        self.assertTrue(os.path.exists(path))
        copy = self.client.upload_model_file(path, "py-copy")
        self.assertEqual(copy.model_id, "py-copy")
        self.assertEqual(len(copy.classes), 2)
        self.client.delete_model("py-copy")
        with self.assertRaises(ForesightError) as ctx:
            self.client.get_model("py-copy")
        self.assertEqual(ctx.exception.code, grpc.StatusCode.NOT_FOUND)
        self.client.delete_model("py-toy")
        self.assertFalse(os.path.exists(path))

    def test_garbage_upload_is_invalid_argument_naming_the_field(self):
        with self.assertRaises(ForesightError) as ctx:
            self.client.upload_model(b"not a bundle", "junk")
        self.assertEqual(ctx.exception.code, grpc.StatusCode.INVALID_ARGUMENT)
        self.assertEqual(ctx.exception.fields, ["bundle"])
        self.assertIn("not a Foresight model bundle", ctx.exception.message)

    def test_malformed_trajectory_names_the_offending_value(self):
        names, trajectories = toy_library()
        trajectories[3].postures[2][5] = float("nan")
        with self.assertRaises(ForesightError) as ctx:
            self.client.train_model(names, trajectories, options=small_options())
        self.assertEqual(ctx.exception.code, grpc.StatusCode.INVALID_ARGUMENT)
        self.assertEqual(ctx.exception.fields, ["trajectory.positions[29]"])

    def test_unknown_model_is_not_found(self):
        with self.assertRaises(ForesightError) as ctx:
            self.client.delete_model("no-such-model")
        self.assertEqual(ctx.exception.code, grpc.StatusCode.NOT_FOUND)

    def test_health_and_reflection_list_the_services(self):
        self.assertEqual(self.client.health(""), "SERVING")
        self.assertEqual(self.client.health("foresight.v1.ModelService"), "SERVING")
        from grpc_reflection.v1alpha import reflection_pb2, reflection_pb2_grpc
        with grpc.insecure_channel(self.address) as channel:
            stub = reflection_pb2_grpc.ServerReflectionStub(channel)
            request = reflection_pb2.ServerReflectionRequest(list_services="")
            replies = list(stub.ServerReflectionInfo(iter([request]), timeout=30))
        names = {s.name for s in replies[0].list_services_response.service}
        self.assertLessEqual({"foresight.v1.ModelService", "grpc.health.v1.Health"}, names)

    def test_example_script_trains_and_lists(self):
        env = dict(os.environ)
        run = [sys.executable, EXAMPLE, "--server", self.address]
        trained = subprocess.run(run + ["train-toy", "--id", "example-toy"], env=env,
                                 capture_output=True, text=True, timeout=300)
        self.assertEqual(trained.returncode, 0, trained.stderr)
        self.assertIn("example-toy: 2 classes", trained.stdout)
        listed = subprocess.run(run + ["list"], env=env, capture_output=True, text=True,
                                timeout=60)
        self.assertEqual(listed.returncode, 0, listed.stderr)
        self.assertIn("example-toy", listed.stdout)
        missing = subprocess.run(run + ["get", "nope"], env=env, capture_output=True, text=True,
                                 timeout=60)
        self.assertEqual(missing.returncode, 1)
        self.assertIn("NOT_FOUND", missing.stderr)


if __name__ == "__main__":
    unittest.main()
