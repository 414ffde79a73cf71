"""The generated protobuf/gRPC modules.

They are generated at build time (CMake target ``foresight_python_stubs``, Debian's protoc and
grpc_python_plugin) into ``<build>/python`` and never committed. Point ``FORESIGHT_PY_STUBS`` at
that directory, or put it on ``PYTHONPATH``.
"""

import os
import sys

_STUBS = os.environ.get("FORESIGHT_PY_STUBS")
if _STUBS and _STUBS not in sys.path:
    sys.path.insert(0, _STUBS)

try:
    from foresight.v1 import geometry_pb2  # noqa: F401
    from foresight.v1 import model_service_pb2
    from foresight.v1 import model_service_pb2_grpc
    from foresight.v1 import planning_service_pb2  # noqa: F401
    from foresight.v1 import planning_service_pb2_grpc  # noqa: F401
    from google.rpc import error_details_pb2
    from google.rpc import status_pb2
    from grpc_health.v1 import health_pb2
    from grpc_health.v1 import health_pb2_grpc
except ImportError as error:  # pragma: no cover - a setup problem, explained
    raise ImportError(
        "foresight_client needs the generated gRPC stubs: build the CMake target "
        "foresight_python_stubs and set FORESIGHT_PY_STUBS=<build dir>/python "
        f"(or add it to PYTHONPATH); import failed with: {error}") from error

__all__ = [
    "geometry_pb2", "model_service_pb2", "model_service_pb2_grpc", "planning_service_pb2",
    "planning_service_pb2_grpc", "error_details_pb2", "status_pb2", "health_pb2",
    "health_pb2_grpc",
]
