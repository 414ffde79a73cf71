"""End-to-end test of the Python session helper (PlanningService) against a real foresight-server.

Trains the toy model over the RPC, then runs whole TICK_MODE_CLIENT sessions, the example script
and the error paths a client meets.
"""

import os
import subprocess
import sys
import time
import unittest

import grpc

from foresight_client import (Client, ForesightError, model_service_pb2, planning_service_pb2,
                              session_start, toy_library)

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _server import NginxProcess, ServerProcess  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
EXAMPLE = os.path.join(HERE, "..", "examples", "session.py")
MODEL = "py-session-toy"


def small(**kwargs):
    settings = dict(tick_mode="client", tick_period=0.1, seed=3, waypoints=24, iterations=5,
                    rollouts=6)
    settings.update(kwargs)
    return session_start(MODEL, **settings)


def serve_toy_model():
    """A server holding the toy model (trained over the RPC), a client of it and the sideways
    reach of the toy library."""
    server = ServerProcess()
    client = Client(server.address)
    client.wait_until_serving("foresight.v1.PlanningService")
    names, trajectories = toy_library()
    options = model_service_pb2.TrainingOptions(
        components=2, seed=5, samples_per_trajectory=30, regression_samples=20,
        voxel_size=0.1, surface_step=0.05)
    client.train_model(names, trajectories, model_id=MODEL, options=options, synthetic=True)
    return server, client, next(t for t in trajectories if t.class_index == 1)


class SessionTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.server, cls.client, cls.reach = serve_toy_model()

    @classmethod
    def tearDownClass(cls):
        cls.client.close()
        cls.server.stop()

    def run_session(self, seed=3):
        ticks = []
        with self.client.open_session(small(seed=seed)) as s:
            posed = 0
            for i in range(8):
                time = 0.15 * i
                while posed < len(self.reach.times) and self.reach.times[posed] <= time:
                    s.send_pose(self.reach.times[posed], self.reach.postures[posed])
                    posed += 1
                ticks.append(s.tick(time))
                served = self.client.get_occupancy(s.session_id, full=True)
                self.assertEqual(served.tick, ticks[-1].tick)
                self.assertEqual(served.voxel_count, len(s.occupancy.voxels))
            started = s.started
        return started, ticks

    def test_whole_client_mode_session(self):
        started, ticks = self.run_session()
        self.assertEqual([c.name for c in started.model.classes], ["forward", "sideways"])
        self.assertEqual(started.planner.waypoints, 24)
        self.assertEqual(len(started.robot_joint_names), 7)
        self.assertEqual([t.tick for t in ticks], list(range(1, 9)))
        self.assertTrue(ticks[0].occupancy.keyframe)
        self.assertFalse(ticks[1].occupancy.keyframe)
        for t in ticks:
            self.assertAlmostEqual(sum(t.class_probabilities), 1.0, places=9)
            self.assertEqual(len(t.task_costs), len(started.tasks))
            if t.HasField("best"):
                times = [p.time for p in t.best.trajectory.points]
                self.assertEqual(list(t.best.trajectory.joint_names), list(started.robot_joint_names))
                self.assertTrue(all(b > a for a, b in zip(times, times[1:])))
        # The reach goes sideways: by its end the posterior says so.
        self.assertGreater(ticks[-1].class_probabilities[1], 0.5)

    def test_replay_is_deterministic(self):
        _, a = self.run_session(seed=11)
        _, b = self.run_session(seed=11)
        for x, y in zip(a, b):
            x.ClearField("timings")
            y.ClearField("timings")
            self.assertEqual(x, y)

    def test_errors(self):
        with self.assertRaises(ForesightError) as ctx:
            self.client.open_session(session_start("no-such-model"))
        self.assertEqual(ctx.exception.code, grpc.StatusCode.INVALID_ARGUMENT)
        self.assertEqual(ctx.exception.fields, ["start.model_id"])
        with self.assertRaises(ForesightError) as ctx:
            self.client.open_session(small(waypoints=2))
        self.assertEqual(ctx.exception.fields, ["start.planner.waypoints"])
        s = self.client.open_session(small())
        s.send_pose(0.0, [0.0] * 11)
        with self.assertRaises(ForesightError) as ctx:
            s.close()
        self.assertEqual(ctx.exception.code, grpc.StatusCode.INVALID_ARGUMENT)
        self.assertEqual(ctx.exception.fields, ["pose.positions"])
        with self.assertRaises(ForesightError) as ctx:
            self.client.get_occupancy("s-unknown")
        self.assertEqual(ctx.exception.code, grpc.StatusCode.NOT_FOUND)

    def test_keypoint_poses(self):
        # Keypoints metres from any human shape: a Diagnostic, the pose ignored, the session on.
        far = {"PELVIS": (0.0, 0.0, 0.9), "SPINE_CHEST": (0.0, 0.0, 3.5),
               "SHOULDER_RIGHT": (4.0, -2.0, 1.4), "ELBOW_RIGHT": (-3.0, 5.0, 0.2),
               "WRIST_RIGHT": (6.0, 6.0, -2.0, 0.5)}
        with self.client.open_session(small()) as s:
            self.assertEqual(s.started.keypoint_joint_set, "azure_kinect")
            self.assertIn("WRIST_RIGHT", s.started.keypoint_joint_names)
            s.send_keypoints(0.0, far)
            tick = s.tick(0.1)
            self.assertEqual(tick.poses_received, 0)
            self.assertEqual(tick.keypoint_fit.poses_ignored, 1)
            self.assertEqual([d.field_violations[0].field for d in s.diagnostics],
                             ["pose.keypoints"])
        with self.assertRaises(ValueError):
            s.send_keypoints(0.0, {"PELVIS": (0.0, 0.0)})
        s = self.client.open_session(small())
        s.send_keypoints(0.0, {"PELVIS": (0.0, 0.0, 0.9), "KNEE_SIDEWAYS": (0.0, 0.0, 0.5)})
        with self.assertRaises(ForesightError) as ctx:
            s.close()
        self.assertEqual(ctx.exception.code, grpc.StatusCode.INVALID_ARGUMENT)
        self.assertEqual(ctx.exception.fields, ["pose.keypoints[1].name"])

    def test_example_script_runs_a_session(self):
        run = subprocess.run([sys.executable, EXAMPLE, "--server", self.server.address,
                              "--model", MODEL], env=dict(os.environ), capture_output=True,
                             text=True, timeout=300)
        self.assertEqual(run.returncode, 0, run.stderr)
        self.assertIn("tick   1", run.stdout)
        self.assertIn("session ended after", run.stdout)


def reach_session(client, reach, resumes=0, after_tick=lambda i, s: None):
    """Ten client-ticked ticks 0.1 s apart over `reach`, calling after_tick(i, session) after
    tick i; returns the session and its ticks."""
    ticks = []
    with client.open_session(small(), resumes=resumes, tries=10, backoff=0.1) as s:
        posed = 0
        for i in range(10):
            time_s = 0.1 * i
            while posed < len(reach.times) and reach.times[posed] <= time_s:
                s.send_pose(reach.times[posed], reach.postures[posed])
                posed += 1
            ticks.append(s.tick(time_s))
            after_tick(i, s)
        return s, ticks


def assert_same_posteriors(test, got, want):
    test.assertEqual([t.tick for t in got], [t.tick for t in want])
    for a, b in zip(got, want):
        test.assertEqual(a.poses_received, b.poses_received)
        for p, q in zip(a.class_probabilities, b.class_probabilities):
            test.assertAlmostEqual(p, q, delta=1e-12)


class ResumeTest(unittest.TestCase):
    """A session its server ends (here: --max-session-age) is continued by the client in a new
    session seeded with its poses; the ticks go on as if nothing happened."""

    @classmethod
    def setUpClass(cls):
        cls.server, cls.client, cls.reach = serve_toy_model()
        # A second server on the same models directory whose sessions expire after about 1 s.
        cls.aging = ServerProcess(["--max-session-age", "1"], models=cls.server.models)
        cls.aging_client = Client(cls.aging.address)
        cls.aging_client.wait_until_serving("foresight.v1.PlanningService")

    @classmethod
    def tearDownClass(cls):
        cls.client.close()
        cls.aging_client.close()
        cls.aging.stop()
        cls.server.stop()

    def session(self, client, pause, resumes=0):
        return reach_session(client, self.reach, resumes, lambda i, s: time.sleep(pause))

    def test_an_expired_session_is_resumed_with_the_same_posterior(self):
        _, want = self.session(self.client, pause=0)
        s, got = self.session(self.aging_client, pause=0.3, resumes=5)
        self.assertGreaterEqual(s.resumes_done, 1)
        self.assertEqual(len(s.session_ids), s.resumes_done + 1)
        self.assertEqual([t.tick for t in got], list(range(1, 11)))
        assert_same_posteriors(self, got, want)

    def test_without_resumes_the_expiry_is_an_error_with_its_reason(self):
        with self.assertRaises(ForesightError) as ctx:
            self.session(self.aging_client, pause=0.3, resumes=0)
        self.assertEqual(ctx.exception.code, grpc.StatusCode.UNAVAILABLE)
        self.assertEqual(ctx.exception.reason, "SESSION_EXPIRED")


class BalancedResumeTest(unittest.TestCase):
    """Through nginx in front of two replicas on one models directory: the replica holding a
    session is killed mid-session, and the client continues it on the other."""

    @classmethod
    def setUpClass(cls):
        cls.first, cls.first_client, cls.reach = serve_toy_model()
        cls.second = ServerProcess(models=cls.first.models)
        cls.nginx = NginxProcess([cls.first.address, cls.second.address])
        cls.client = Client(cls.nginx.address)
        cls.client.wait_until_serving("foresight.v1.PlanningService")

    @classmethod
    def tearDownClass(cls):
        cls.client.close()
        cls.first_client.close()
        cls.nginx.stop()
        for server in (cls.second, cls.first):  # the first holds the shared models directory
            if server.process.poll() is None:
                server.stop()
            else:
                server.tmp.cleanup()

    def test_a_killed_replicas_session_goes_on_on_the_other(self):
        def kill_holder(i, session):
            if i == 3:
                holder = next(p for p in (self.first, self.second)
                              if session.session_id in p.log())
                holder.process.kill()
                holder.process.wait()

        _, want = reach_session(self.first_client, self.reach)
        s, got = reach_session(self.client, self.reach, resumes=3, after_tick=kill_holder)
        self.assertEqual(s.resumes_done, 1)
        self.assertEqual([t.tick for t in got], list(range(1, 11)))
        assert_same_posteriors(self, got, want)


if __name__ == "__main__":
    unittest.main()
