"""The package's exceptions: refused calls, failed operations, unusable scenarios."""

from __future__ import annotations

import dataclasses
from typing import Optional, Sequence

import grpc

from . import pb

STATUS_DETAILS_KEY = "grpc-status-details-bin"


@dataclasses.dataclass(frozen=True)
class FieldViolation:
    """One bad field of a request (google.rpc.BadRequest), named by its path in the request."""

    field: str
    description: str


@dataclasses.dataclass(frozen=True)
class Violation:
    """A failed precondition or exceeded limit (google.rpc.PreconditionFailure / QuotaFailure)."""

    kind: str
    subject: str
    description: str


class Error(Exception):
    """The base of every swarmgear exception."""


class RpcError(Error, grpc.RpcError):
    """A refused gRPC call, with the google.rpc details the server attached.

    `code()` and `details()` answer as on `grpc.RpcError`, so `except grpc.RpcError` still works.
    `field_violations` lists the `google.rpc.BadRequest` violations (INVALID_ARGUMENT),
    `violations` the `PreconditionFailure` and `QuotaFailure` ones, `status` is the decoded
    `google.rpc.Status` of the `grpc-status-details-bin` trailer (None when absent).
    """

    def __init__(
        self,
        code: grpc.StatusCode,
        message: str,
        *,
        field_violations: Sequence[FieldViolation] = (),
        violations: Sequence[Violation] = (),
        status: Optional["pb.status.Status"] = None,
    ):
        lines = [f"{code.name}: {message}"]
        lines += [f"  {v.field}: {v.description}" for v in field_violations]
        lines += [f"  {v.subject}: {v.description}" for v in violations]
        super().__init__("\n".join(lines))
        self._code = code
        self._message = message
        self.field_violations = list(field_violations)
        self.violations = list(violations)
        self.status = status

    def code(self) -> grpc.StatusCode:
        """The gRPC status code."""
        return self._code

    def details(self) -> str:
        """The status message."""
        return self._message

    @classmethod
    def from_grpc(cls, err: grpc.RpcError) -> "RpcError":
        """Decodes a grpc error (a `grpc.Call`), its status details included."""
        code = err.code() if hasattr(err, "code") else grpc.StatusCode.UNKNOWN
        message = (err.details() if hasattr(err, "details") else None) or ""
        status = None
        trailers = err.trailing_metadata() if hasattr(err, "trailing_metadata") else None
        for key, value in trailers or ():
            if key == STATUS_DETAILS_KEY:
                status = pb.status.Status.FromString(value)
        fields, others = decode_details(status.details if status is not None else ())
        return cls(code, message, field_violations=fields, violations=others, status=status)


def decode_details(details) -> tuple[list[FieldViolation], list[Violation]]:
    """The BadRequest field violations and the precondition / quota violations among `details`
    (a sequence of `google.protobuf.Any`); other detail types are skipped."""
    fields: list[FieldViolation] = []
    others: list[Violation] = []
    for any_ in details:
        name = any_.type_url.rsplit("/", 1)[-1]
        if name == "google.rpc.BadRequest":
            bad = pb.error_details.BadRequest.FromString(any_.value)
            fields += [FieldViolation(v.field, v.description) for v in bad.field_violations]
        elif name == "google.rpc.PreconditionFailure":
            pre = pb.error_details.PreconditionFailure.FromString(any_.value)
            others += [Violation(v.type or "precondition", v.subject, v.description) for v in pre.violations]
        elif name == "google.rpc.QuotaFailure":
            quota = pb.error_details.QuotaFailure.FromString(any_.value)
            others += [Violation("quota", v.subject, v.description) for v in quota.violations]
    return fields, others


class OperationError(Error):
    """A study's operation ended with an error (its google.rpc.Status).

    `code` is the `grpc.StatusCode` of the status, `message` its message, `operation` and
    `study` the names, `field_violations` / `violations` its decoded details.
    """

    def __init__(self, operation: str, study: str, status: "pb.status.Status"):
        self.code = _status_code(status.code)
        self.message = status.message
        self.operation = operation
        self.study = study
        self.status = status
        self.field_violations, self.violations = decode_details(status.details)
        lines = [f"{operation} ({study or 'no study'}) failed: {self.code.name}: {self.message}"]
        lines += [f"  {v.field}: {v.description}" for v in self.field_violations]
        lines += [f"  {v.subject}: {v.description}" for v in self.violations]
        super().__init__("\n".join(lines))


class ScenarioError(Error):
    """`swarmgear request` refused a scenario file (its exit code and message)."""

    def __init__(self, path: str, exit_code: int, message: str):
        self.path = path
        self.exit_code = exit_code
        self.message = message
        super().__init__(f"{path}: swarmgear request exited with {exit_code}: {message}")


class CliNotFoundError(Error, FileNotFoundError):
    """The `swarmgear` CLI (needed to read scenario TOML files) is not installed."""


def _status_code(value: int) -> grpc.StatusCode:
    for code in grpc.StatusCode:
        if code.value[0] == value:
            return code
    return grpc.StatusCode.UNKNOWN
