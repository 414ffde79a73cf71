"""Rich gRPC errors (google.rpc.Status details) as Python exceptions."""

from typing import List, NamedTuple, Optional

import grpc

from foresight_client import _stubs


class FieldViolation(NamedTuple):
    """One malformed request field, from a google.rpc.BadRequest detail."""

    field: str  #: dotted path, e.g. "trajectory.positions[30]"
    description: str


class ForesightError(Exception):
    """A failed Foresight RPC: its status code, message and decoded details."""

    def __init__(self, code: grpc.StatusCode, message: str,
                 field_violations: Optional[List[FieldViolation]] = None,
                 reason: str = ""):
        super().__init__(f"{code.name}: {message}")
        self.code = code
        self.message = message
        #: Offending fields (INVALID_ARGUMENT), from google.rpc.BadRequest.
        self.field_violations = field_violations or []
        #: Machine-readable reason (e.g. "TRAINING_CAP_REACHED"), from google.rpc.ErrorInfo.
        self.reason = reason

    @property
    def fields(self) -> List[str]:
        """The paths of the offending fields."""
        return [v.field for v in self.field_violations]

    @classmethod
    def from_rpc_error(cls, error: grpc.RpcError) -> "ForesightError":
        """Decodes the grpc-status-details-bin trailer of `error`, if any."""
        code = error.code() if hasattr(error, "code") else grpc.StatusCode.UNKNOWN
        message = error.details() if hasattr(error, "details") else str(error)
        violations: List[FieldViolation] = []
        reason = ""
        trailers = error.trailing_metadata() if hasattr(error, "trailing_metadata") else None
        for key, value in trailers or ():
            if key != "grpc-status-details-bin":
                continue
            status = _stubs.status_pb2.Status.FromString(value)
            for detail in status.details:
                bad = _stubs.error_details_pb2.BadRequest()
                info = _stubs.error_details_pb2.ErrorInfo()
                if detail.Is(bad.DESCRIPTOR):
                    detail.Unpack(bad)
                    violations += [FieldViolation(v.field, v.description)
                                   for v in bad.field_violations]
                elif detail.Is(info.DESCRIPTOR):
                    detail.Unpack(info)
                    reason = info.reason
        return cls(code, message or "", violations, reason)
