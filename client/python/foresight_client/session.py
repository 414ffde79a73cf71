"""A synchronous helper over foresight.v1.PlanningService.Session (one planning session)."""

import queue
import threading
import time
from typing import Dict, Iterator, List, Mapping, Optional, Sequence

import grpc

from foresight_client import _stubs
from foresight_client.errors import ForesightError

pb = _stubs.planning_service_pb2

_END = object()  # ends the request stream (half-close)


def session_start(model_id: str, scene_id: str = "pr2_two_cups", tick_mode: str = "client",
                  tick_period: float = 0.1, seed: int = 0, reported: bool = False,
                  label: str = "", **planner) -> "pb.SessionStart":
    """A SessionStart. `tick_mode` is "client" (TickRequest per tick) or "timed" (the server's
    clock); `reported` chooses EXECUTION_MODE_REPORTED; `planner` sets PlannerParameters fields
    (waypoints=24, iterations=5, time_limit=..., ...); unset fields take the server's defaults,
    which SessionStarted.planner echoes."""
    modes = {"client": pb.TICK_MODE_CLIENT, "timed": pb.TICK_MODE_TIMED}
    if tick_mode not in modes:
        raise ValueError(f"tick_mode must be 'client' or 'timed', got {tick_mode!r}")
    start = pb.SessionStart(model_id=model_id, scene_id=scene_id, tick_mode=modes[tick_mode],
                            tick_period=tick_period, seed=seed, label=label,
                            execution=pb.EXECUTION_MODE_REPORTED if reported
                            else pb.EXECUTION_MODE_SIMULATED)
    for name, value in planner.items():
        setattr(start.planner, name, value)
    return start


class OccupancyView:
    """The predicted occupancy as a client holds it: voxel index -> probability, patched with
    every OccupancyUpdate (a keyframe replaces the set, a delta updates it)."""

    def __init__(self):
        self.voxels: Dict[int, float] = {}
        self.version: Optional[int] = None

    def apply(self, update: "pb.OccupancyUpdate") -> None:
        """Raises ValueError for a delta on another version than the one held (the caller should
        send a KeyframeRequest)."""
        if not update.keyframe and update.base_version != self.version:
            raise ValueError(f"delta on version {update.base_version}, holding {self.version}")
        if update.keyframe:
            self.voxels = {}
        for index, p in zip(update.voxel_indices, update.probabilities):
            if p < update.threshold:
                self.voxels.pop(index, None)
            else:
                self.voxels[index] = p
        self.version = update.version


def resumable(error: ForesightError) -> bool:
    """Whether a session that ended with `error` can be continued in a new one: the server drained
    it or let it expire (UNAVAILABLE, reason SESSION_DRAINING / SESSION_EXPIRED), the server or the
    connection went away (UNAVAILABLE), or a proxy reset the stream because the server behind it
    died (INTERNAL "RST_STREAM", what nginx sends; a server's own INTERNAL is not retried)."""
    if error.code == grpc.StatusCode.UNAVAILABLE:
        return True
    return error.code == grpc.StatusCode.INTERNAL and "RST_STREAM" in error.message


class Session:
    """One planning session. Sends from the caller's thread; a background reader collects the
    server's messages, so a slow caller only makes the server skip ticks (latest-wins).

    >>> with Session(client, session_start("toy", waypoints=24)) as s:
    ...     s.send_pose(0.0, posture)
    ...     tick = s.tick()           # TICK_MODE_CLIENT: one tick now
    ...     print(tick.class_probabilities, len(s.occupancy.voxels))

    Every TickUpdate read is applied to `occupancy`; `diagnostics` keeps the server's
    Diagnostic messages (recoverable problems: the message was ignored).

    With `resumes` > 0, a session that its server drains or loses (see `resumable`) is continued
    by `tick` and `read_tick` in a new session, through a balancer on another replica: the new one
    is seeded with every pose sent so far (SessionStart.resume) and starts from the last robot
    state received, and the interrupted call is made again (`tick` asks for the same tick).
    `session_ids` lists every session this object ran, `resumes_done` how many were continued.
    Opening a session retries UNAVAILABLE `tries` times with exponential backoff from `backoff` s.
    """

    def __init__(self, stub, start: "pb.SessionStart", timeout: Optional[float] = None,
                 started_timeout: float = 120.0, resumes: int = 0, tries: int = 1,
                 backoff: float = 0.25):
        self._stub = stub
        self._start = start
        self._timeout = timeout
        self._started_timeout = started_timeout
        self._resumes = resumes
        self._tries = max(1, tries)
        self._backoff = backoff
        self._seq = 0
        self._history: List["pb.HumanPose"] = []  # every pose sent, for a resumed session
        self._last_tick: Optional["pb.TickUpdate"] = None
        self.occupancy = OccupancyView()
        self.diagnostics: List["pb.Diagnostic"] = []
        self.error: Optional[ForesightError] = None
        self.session_ids: List[str] = []
        self.resumes_done = 0
        self._open(start)

    def __enter__(self) -> "Session":
        return self

    def __exit__(self, *exc) -> None:
        if exc[0] is None:
            self.close()
        else:
            self.cancel()

    # Sending ----------------------------------------------------------------------------------

    def send_pose(self, time: float, positions: Sequence[float]) -> None:
        """One observed posture: 12 values (DOF_NAMES order, m / rad, recording frame) at `time`,
        s on the session clock."""
        pose = pb.HumanPose(time=time, positions=list(positions))
        self._history.append(pose)
        self._send(pb.SessionRequest(pose=pose))

    def send_keypoints(self, time: float, keypoints: Mapping[str, Sequence[float]]) -> None:
        """One observed pose as a body tracker gives it: joint name -> (x, y, z) in m, frame R, or
        (x, y, z, confidence) with the confidence in [0, 1] (1 when left out; 0 = occluded), in
        the session's joint set (SessionStart.keypoints; the names are in
        started.keypoint_joint_names), at `time`, s on the session clock. The server fits the
        human model to them; every tick's keypoint_fit says how well."""
        pose = pb.HumanPose(time=time)
        for name, value in keypoints.items():
            v = [float(x) for x in value]
            if len(v) not in (3, 4):
                raise ValueError(f"keypoint {name!r}: give (x, y, z) or (x, y, z, confidence), "
                                 f"got {len(v)} values")
            k = pose.keypoints.add(name=name, confidence=v[3] if len(v) == 4 else 1.0)
            k.position.x, k.position.y, k.position.z = v[:3]
        self._history.append(pose)
        self._send(pb.SessionRequest(pose=pose))

    def report_robot_state(self, positions: Sequence[float], time: float = 0.0) -> None:
        """EXECUTION_MODE_REPORTED: the robot's measured joint positions, rad."""
        self._send(pb.SessionRequest(robot_state=pb.RobotState(time=time, positions=list(positions))))

    def request_keyframe(self) -> None:
        """Asks for an occupancy keyframe in the next delivered tick."""
        self._send(pb.SessionRequest(keyframe=pb.KeyframeRequest()))

    def tick(self, time: Optional[float] = None, timeout: float = 120.0) -> "pb.TickUpdate":
        """TICK_MODE_CLIENT: computes one tick now (at session time `time`; None = the previous
        tick's plus tick_period) and returns it."""
        while True:
            request = pb.TickRequest()
            if time is not None:
                request.time = time
            self._send(pb.SessionRequest(tick=request))
            try:
                return self._read_tick(timeout)
            except ForesightError as error:
                self._resume_or_raise(error)

    def read_tick(self, timeout: float = 120.0) -> "pb.TickUpdate":
        """The next tick the server sends (TICK_MODE_TIMED: every tick_period)."""
        while True:
            try:
                return self._read_tick(timeout)
            except ForesightError as error:
                self._resume_or_raise(error)

    def octomap(self, full: bool = False, threshold: float = 0.0,
                timeout: float = 120.0) -> "pb.GetOccupancyResponse":
        """The latest tick's occupancy as an OctoMap file, asked on this session's stream (so it
        reaches the replica holding the session through any balancer); `full`: .ot, else .bt."""
        fmt = pb.OCTOMAP_FORMAT_FULL if full else pb.OCTOMAP_FORMAT_BINARY
        self._send(pb.SessionRequest(octomap=pb.OctomapRequest(format=fmt,
                                                               occupancy_threshold=threshold)))
        return self._next("octomap", timeout).octomap

    def close(self, timeout: float = 120.0) -> List["pb.TickUpdate"]:
        """Half-closes the stream: the server finishes what it was sent and ends the call with OK.
        Returns the ticks that were still unread; raises ForesightError if the call failed. With
        `resumes`, a session the server ended resumably after the last tick asked for is closed
        without an error: there is nothing left to resume."""
        self._requests.put(_END)
        rest = []
        while True:
            try:
                rest.append(self._next("tick", timeout).tick)
            except _EndOfStream:
                break
            except ForesightError as error:
                if self._resumes > 0 and resumable(error):
                    break
                raise
        self._reader.join(timeout)
        if self.error is not None and not (self._resumes > 0 and resumable(self.error)):
            raise self.error
        return rest

    def cancel(self) -> None:
        """Drops the call (the server sees CANCELLED)."""
        self._requests.put(_END)
        self._call.cancel()

    # Internals --------------------------------------------------------------------------------

    def _open(self, start: "pb.SessionStart") -> None:
        """Starts a call with `start` and waits for SessionStarted, retrying UNAVAILABLE."""
        wait = self._backoff
        for attempt in range(1, self._tries + 1):
            self._requests: "queue.Queue" = queue.Queue()
            self._responses: "queue.Queue" = queue.Queue()
            self.error = None
            self._call = self._stub.Session(self._request_iterator(self._requests),
                                            timeout=self._timeout)
            self._reader = threading.Thread(target=self._read, args=(self._call, self._responses),
                                            daemon=True)
            self._reader.start()
            self._send(pb.SessionRequest(start=start))
            try:
                message = self._next("started", self._started_timeout)
            except ForesightError as error:
                if error.code != grpc.StatusCode.UNAVAILABLE or attempt == self._tries:
                    raise
                time.sleep(wait)
                wait = min(2 * wait, 8.0)
                continue
            self.started: "pb.SessionStarted" = message.started
            self.session_id: str = self.started.session_id
            self.session_ids.append(self.session_id)
            return

    def _resume_or_raise(self, error: ForesightError) -> None:
        if not resumable(error) or self.resumes_done >= self._resumes:
            raise error
        self.resumes_done += 1
        self._requests.put(_END)
        start = pb.SessionStart()
        start.CopyFrom(self._start)
        start.resume.resume_key = self.started.resume_key
        start.resume.previous_session_id = self.session_id
        start.resume.poses.extend(self._history)
        if self._last_tick is not None:
            start.resume.ticks = self._last_tick.tick
            start.start_state.CopyFrom(self._last_tick.robot_state)
        self.occupancy = OccupancyView()  # the new session starts with a keyframe
        self._open(start)

    def _read_tick(self, timeout: float) -> "pb.TickUpdate":
        tick = self._next("tick", timeout).tick
        self._last_tick = tick
        return tick

    def _send(self, request: "pb.SessionRequest") -> None:
        self._seq += 1
        request.seq = self._seq
        self._requests.put(request)

    @staticmethod
    def _request_iterator(requests: "queue.Queue") -> Iterator["pb.SessionRequest"]:
        while True:
            request = requests.get()
            if request is _END:
                return
            yield request

    def _read(self, call, responses: "queue.Queue") -> None:
        try:
            for message in call:
                responses.put(message)
        except grpc.RpcError as error:
            if error.code() != grpc.StatusCode.CANCELLED or self.error is None:
                self.error = ForesightError.from_rpc_error(error)
        responses.put(_END)

    def _next(self, kind: str, timeout: float):
        while True:
            try:
                message = self._responses.get(timeout=timeout)
            except queue.Empty:
                raise TimeoutError(f"no {kind} message within {timeout} s") from None
            if message is _END:
                self._responses.put(_END)  # later reads see the end too
                if self.error is not None:
                    raise self.error
                raise _EndOfStream(f"the session ended before a {kind} message")
            if message.HasField("diagnostic"):
                self.diagnostics.append(message.diagnostic)
                continue
            if message.HasField("tick"):
                self.occupancy.apply(message.tick.occupancy)
            if message.HasField(kind):
                return message


class _EndOfStream(ForesightError):
    def __init__(self, message: str):
        super().__init__(grpc.StatusCode.OK, message)
