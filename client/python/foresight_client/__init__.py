"""Python client of the Foresight gRPC API (foresight.v1).

Needs Debian's python3-grpcio and python3-protobuf, and the stubs generated at build time
(CMake target foresight_python_stubs; set FORESIGHT_PY_STUBS=<build dir>/python).
"""

from foresight_client.client import DOF_NAMES, Client, Trajectory, toy_library
from foresight_client.errors import FieldViolation, ForesightError
from foresight_client.session import OccupancyView, Session, session_start
from foresight_client._stubs import model_service_pb2 as model_service_pb2
from foresight_client._stubs import planning_service_pb2 as planning_service_pb2

__all__ = ["Client", "DOF_NAMES", "FieldViolation", "ForesightError", "OccupancyView", "Session",
           "Trajectory", "model_service_pb2", "planning_service_pb2", "session_start",
           "toy_library"]
