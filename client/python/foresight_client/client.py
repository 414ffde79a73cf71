"""A small synchronous client of foresight.v1.ModelService and the gRPC health service."""

import ipaddress
import math
import time
from typing import Callable, Iterable, Iterator, List, Optional, Sequence

import grpc

from foresight_client import _stubs
from foresight_client.errors import ForesightError
from foresight_client.session import Session

pb = _stubs.model_service_pb2
planning_pb = _stubs.planning_service_pb2
health_pb2 = _stubs.health_pb2

#: The 12 posture DoFs in the order every pose uses (m for the translations, rad for the rest).
DOF_NAMES = ("PelvisTransX", "PelvisTransY", "PelvisTransZ", "PelvisRotZ", "TorsoX", "TorsoY",
             "TorsoZ", "rShoulderX", "rShoulderZ", "rShoulderY", "rArmTrans", "rElbowZ")

_MAX_MESSAGE = 64 << 20  # the server's default message limit, bytes


class Trajectory:
    """One recorded human motion for TrainModel.

    `postures` is a sequence of N >= 2 postures of 12 values each (DOF_NAMES order, m and rad,
    the recording frame); `times` is None (index-timed) or N non-decreasing capture times, s.
    """

    def __init__(self, class_index: int, postures: Sequence[Sequence[float]],
                 times: Optional[Sequence[float]] = None, source: str = ""):
        self.class_index = class_index
        self.postures = postures
        self.times = times
        self.source = source

    def to_proto(self) -> "pb.TrainingTrajectory":
        msg = pb.TrainingTrajectory(class_index=self.class_index, source=self.source)
        for posture in self.postures:
            msg.positions.extend(posture)
        if self.times is not None:
            msg.times.extend(self.times)
        return msg


class Client:
    """Talks to one Foresight server. Every call raises ForesightError on failure.

    >>> with Client("127.0.0.1:50051") as c:
    ...     c.wait_until_serving()
    ...     print([m.model_id for m in c.list_models()])
    """

    def __init__(self, address: str, timeout: float = 60.0, tls: bool = False,
                 ca: Optional[str] = None, cert: Optional[str] = None, key: Optional[str] = None,
                 server_name: Optional[str] = None, token: Optional[str] = None,
                 token_file: Optional[str] = None):
        """`timeout`: deadline of each unary call, s.

        Connection security, as the `foresight` command's options: `tls` verifies the server's
        certificate against the system's CAs, or against the PEM file `ca` (implies `tls`);
        `cert`/`key` are PEM files of a client certificate for mutual TLS; `server_name` is the
        name the certificate must carry when it is not the host of `address`. `token` (or the
        first line of `token_file`) is sent as "authorization: Bearer TOKEN" on every call;
        without TLS only to a loopback server (ValueError otherwise).
        """
        self.timeout = timeout
        options = [
            ("grpc.max_receive_message_length", _MAX_MESSAGE),
            ("grpc.max_send_message_length", _MAX_MESSAGE),
            # Must not ping more often than the server accepts (every 5 s).
            ("grpc.keepalive_time_ms", 20000),
            ("grpc.keepalive_timeout_ms", 10000),
        ]
        if token_file is not None:
            with open(token_file, encoding="utf-8") as f:
                token = f.readline().strip()
            if not token:
                raise ValueError(f"token_file {token_file}: the first line holds no token")
        if (cert is None) != (key is None):
            raise ValueError("cert and key go together")
        tls = tls or ca is not None or cert is not None or server_name is not None
        if tls:
            credentials = grpc.ssl_channel_credentials(
                root_certificates=_read(ca), private_key=_read(key), certificate_chain=_read(cert))
            if server_name is not None:
                options.append(("grpc.ssl_target_name_override", server_name))
        elif token is not None:
            if not _is_loopback(address):
                raise ValueError(f"a token to {address} needs tls: it would cross the network in "
                                 "clear")
            # Still plaintext, but gRPC then allows call credentials on the channel.
            credentials = grpc.local_channel_credentials(grpc.LocalConnectionType.LOCAL_TCP)
        else:
            credentials = None
        if token is not None:
            credentials = grpc.composite_channel_credentials(
                credentials, grpc.access_token_call_credentials(token))
        if credentials is None:
            self._channel = grpc.insecure_channel(address, options=options)
        else:
            self._channel = grpc.secure_channel(address, credentials, options=options)
        self._models = _stubs.model_service_pb2_grpc.ModelServiceStub(self._channel)
        self._health = _stubs.health_pb2_grpc.HealthStub(self._channel)
        self._planning = _stubs.planning_service_pb2_grpc.PlanningServiceStub(self._channel)

    def close(self) -> None:
        self._channel.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # Health ---------------------------------------------------------------------------------

    def health(self, service: str = "") -> str:
        """The serving status name of `service` ("" = the whole server), e.g. "SERVING"."""
        try:
            reply = self._health.Check(health_pb2.HealthCheckRequest(service=service),
                                       timeout=self.timeout)
        except grpc.RpcError as error:
            raise ForesightError.from_rpc_error(error) from None
        return health_pb2.HealthCheckResponse.ServingStatus.Name(reply.status)

    def wait_until_serving(self, service: str = "", timeout: float = 60.0) -> None:
        """Polls the health service until `service` is SERVING; raises TimeoutError after
        `timeout` s (the server answers NOT_SERVING while it loads its models)."""
        deadline = time.monotonic() + timeout
        last = "no answer"
        while time.monotonic() < deadline:
            try:
                last = self.health(service)
                if last == "SERVING":
                    return
            except ForesightError as error:
                last = str(error)
            time.sleep(0.05)
        raise TimeoutError(f"server not SERVING after {timeout} s (last: {last})")

    # Models ---------------------------------------------------------------------------------

    def list_models(self) -> List["pb.Model"]:
        """Every model on the server, ordered by id."""
        return list(self._unary(self._models.ListModels, pb.ListModelsRequest()).models)

    def get_model(self, model_id: str) -> "pb.Model":
        """One model (NOT_FOUND for an unknown id)."""
        return self._unary(self._models.GetModel, pb.GetModelRequest(model_id=model_id)).model

    def upload_model(self, bundle: bytes, model_id: str = "") -> "pb.Model":
        """Stores a bundle file's bytes; the server assigns an id when `model_id` is empty."""
        request = pb.UploadModelRequest(model_id=model_id, bundle=bundle)
        return self._unary(self._models.UploadModel, request).model

    def upload_model_file(self, path: str, model_id: str = "") -> "pb.Model":
        """Stores the bundle file at `path`."""
        with open(path, "rb") as f:
            return self.upload_model(f.read(), model_id)

    def delete_model(self, model_id: str) -> None:
        """Deletes a model (NOT_FOUND for an unknown id)."""
        self._unary(self._models.DeleteModel, pb.DeleteModelRequest(model_id=model_id))

    def train_model(self, class_names: Sequence[str], trajectories: Iterable[Trajectory],
                    model_id: str = "", options: Optional["pb.TrainingOptions"] = None,
                    library_name: str = "", synthetic: bool = False,
                    on_progress: Optional[Callable[["pb.TrainingProgress"], None]] = None,
                    timeout: Optional[float] = None) -> "pb.Model":
        """Streams a motion library to TrainModel and returns the stored model.

        `on_progress` sees each progress message (latest-wins: a slow reader sees fewer).
        `timeout` bounds the whole call, s (None = no deadline).
        """
        start = pb.TrainModelStart(model_id=model_id, class_names=list(class_names),
                                   library_name=library_name, synthetic=synthetic)
        if options is not None:
            start.options.CopyFrom(options)

        def requests() -> Iterator["pb.TrainModelRequest"]:
            yield pb.TrainModelRequest(start=start)
            for t in trajectories:
                yield pb.TrainModelRequest(trajectory=t.to_proto())

        model = None
        try:
            for reply in self._models.TrainModel(requests(), timeout=timeout):
                if reply.HasField("progress") and on_progress is not None:
                    on_progress(reply.progress)
                if reply.HasField("model"):
                    model = reply.model
        except grpc.RpcError as error:
            raise ForesightError.from_rpc_error(error) from None
        if model is None:
            raise ForesightError(grpc.StatusCode.INTERNAL, "TrainModel ended without a model")
        return model

    # Planning -------------------------------------------------------------------------------

    def open_session(self, start: "planning_pb.SessionStart",
                     timeout: Optional[float] = None, resumes: int = 0, tries: int = 1,
                     backoff: float = 0.25) -> Session:
        """Starts a planning session (see session_start()) and returns it once the server has
        answered with SessionStarted; raises ForesightError when it refuses the start.
        `timeout` bounds each session call, s (None = no deadline). `resumes`: how many times a
        session the server drains or loses is continued in a new one (Session); `tries` and
        `backoff`: attempts to open a session while the server is UNAVAILABLE and the first wait
        between them, s (doubling)."""
        return Session(self._planning, start, timeout=timeout, resumes=resumes, tries=tries,
                       backoff=backoff)

    def get_occupancy(self, session_id: str, full: bool = False,
                      threshold: float = 0.0) -> "planning_pb.GetOccupancyResponse":
        """A live session's current predicted occupancy as OctoMap bytes: .bt (occupied/free at
        `threshold`, 0 = 0.5) or, with `full`, .ot (every probability)."""
        request = planning_pb.GetOccupancyRequest(
            session_id=session_id, occupancy_threshold=threshold,
            format=planning_pb.OCTOMAP_FORMAT_FULL if full else planning_pb.OCTOMAP_FORMAT_BINARY)
        return self._unary(self._planning.GetOccupancy, request)

    def _unary(self, method, request):
        try:
            return method(request, timeout=self.timeout)
        except grpc.RpcError as error:
            raise ForesightError.from_rpc_error(error) from None


def _read(path: Optional[str]) -> Optional[bytes]:
    if path is None:
        return None
    with open(path, "rb") as f:
        return f.read()


def _is_loopback(address: str) -> bool:
    """True when the host of HOST:PORT is this machine only (127.0.0.0/8, ::1, localhost)."""
    if address.startswith("unix:"):
        return True
    host = address.rsplit(":", 1)[0] if not address.startswith("[") else address[1:].split("]")[0]
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def toy_library(per_class: int = 5, postures: int = 30):
    """A clearly synthetic two-class library for demos and tests: from a fixed rest posture the
    right arm reaches forward (class 0) or sideways (class 1) along a minimum-jerk profile, with a
    small deterministic wobble per trajectory. Returns (class_names, [Trajectory])."""
    rest = [-0.18, -1.83, 0.76, 1.25, 0.1, 0.03, 0.0, 1.33, -0.18, -0.37, 0.1, 0.4]
    out = []
    for c in range(2):
        for n in range(per_class):
            wobble = 0.01 * math.sin(1.7 * n + 0.3 * c)
            rows = []
            for i in range(postures):
                s = i / (postures - 1)
                phase = s * s * s * (10 - 15 * s + 6 * s * s)
                q = list(rest)
                q[7] -= (0.8 + wobble) * phase
                q[8] += (0.6 if c == 0 else -0.4) * phase + wobble
                q[11] += 0.5 * phase
                rows.append(q)
            times = [0.04 * i for i in range(postures)]
            out.append(Trajectory(c, rows, times, source=f"toy_{c}_{n}"))
    return ["forward", "sideways"], out
