"""The connection to swarmgear-server: `connect`, `Client` and the study `Operation` handle."""

from __future__ import annotations

import os
import time
import uuid
from typing import Any, Callable, Dict, Iterator, Mapping, Optional, Tuple, Union

import grpc
from google.protobuf import json_format

from . import pb
from .errors import OperationError, RpcError
from .results import Result
from .scenario import load_request

PathOrBytes = Union[str, os.PathLike, bytes]
Progress = Callable[["pb.studies.OperationMetadata"], None]

#: Which CreateStudyRequest field, request message and response message each kind uses.
KINDS: Dict[str, Tuple[type, type]] = {
    "formation": (pb.swarmgear.TuneFormationRequest, pb.swarmgear.TuneFormationResponse),
    "gait": (pb.swarmgear.TuneGaitRequest, pb.swarmgear.TuneGaitResponse),
    "mission": (pb.swarmgear.TuneMissionRequest, pb.swarmgear.TuneMissionResponse),
    "calibration": (pb.swarmgear.CalibrateDronesRequest, pb.swarmgear.CalibrateDronesResponse),
}
_STUDY_KINDS = {
    "formation": pb.studies.STUDY_KIND_FORMATION,
    "sweep": pb.studies.STUDY_KIND_SWEEP,
    "gait": pb.studies.STUDY_KIND_GAIT,
    "mission": pb.studies.STUDY_KIND_MISSION,
    "calibration": pb.studies.STUDY_KIND_CALIBRATION,
}
_KIND_OF_RESPONSE = {resp.DESCRIPTOR.full_name: kind for kind, (_, resp) in KINDS.items()}

#: The longest single WaitOperation call, s (a wait is a loop of bounded waits).
WAIT_BOUND_S = 5.0


def connect(
    address: str,
    *,
    tls: bool = False,
    root_certificates: Optional[PathOrBytes] = None,
    client_cert: Optional[PathOrBytes] = None,
    client_key: Optional[PathOrBytes] = None,
    token: Optional[str] = None,
    timeout_s: float = 60.0,
    options: Optional[list] = None,
) -> "Client":
    """Opens a channel to swarmgear-server at `address` ("host:port"; an `http://` or
    `https://` prefix is accepted, `https` meaning TLS).

    `tls` turns TLS on (implied by any certificate argument); `root_certificates` is the PEM CA
    bundle that signs the server's certificate (path or bytes; default the system roots);
    `client_cert` and `client_key` are the PEM pair for mutual TLS; `token` is sent on every call
    as `authorization: Bearer TOKEN`; `timeout_s` is the deadline of each unary call. The channel
    connects lazily: a wrong address or certificate shows at the first call as an `RpcError`
    (UNAVAILABLE).
    """
    if address.startswith("https://"):
        address, tls = address[len("https://"):], True
    elif address.startswith("http://"):
        address = address[len("http://"):]
    address = address.rstrip("/")
    if (client_cert is None) != (client_key is None):
        raise ValueError("mutual TLS needs both client_cert and client_key")
    tls = tls or root_certificates is not None or client_cert is not None
    if tls:
        creds = grpc.ssl_channel_credentials(
            root_certificates=_read(root_certificates),
            private_key=_read(client_key),
            certificate_chain=_read(client_cert),
        )
        channel = grpc.secure_channel(address, creds, options=options)
    else:
        channel = grpc.insecure_channel(address, options=options)
    return Client(channel, token=token, timeout_s=timeout_s, address=address)


class Client:
    """A swarmgear-server connection: studies (tune, list, compare, delete), their operations,
    and the TuningService's Simulate. Use as a context manager or call `close()`.

    Every refused call raises `swarmgear.RpcError` (a `grpc.RpcError`) with the decoded
    field violations. `channel` is the (token-carrying) channel, for other stubs such as health.
    """

    def __init__(self, channel: grpc.Channel, *, token: Optional[str] = None, timeout_s: float = 60.0, address: str = ""):
        self._raw_channel = channel
        self.address = address
        self.timeout_s = timeout_s
        self.channel = grpc.intercept_channel(channel, _Token(token)) if token else channel
        self.tuning = pb.swarmgear_grpc.TuningServiceStub(self.channel)
        self.study_service = pb.studies_grpc.StudyServiceStub(self.channel)
        self.operations = pb.operations_grpc.OperationsStub(self.channel)

    def close(self) -> None:
        """Closes the channel."""
        self._raw_channel.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def call(self, method: Callable, request: Any, *, timeout_s: Optional[float] = None) -> Any:
        """One unary call on a stub method, with the client's deadline; a refusal raises RpcError."""
        try:
            return method(request, timeout=self.timeout_s if timeout_s is None else timeout_s)
        except grpc.RpcError as err:
            if isinstance(err, RpcError):
                raise
            raise RpcError.from_grpc(err) from err

    # ----------------------------------------------------------------------------- tuning

    def request(self, spec: Any, kind: Optional[str] = None) -> Tuple[str, Any]:
        """`(kind, request message)` for a `tune` spec: a scenario TOML path (through `swarmgear
        request`), a dict (json_format.ParseDict into the request of `kind`), or a message."""
        if isinstance(spec, (str, os.PathLike)):
            message = load_request(spec, kind)
            return _kind_of(message), message
        if isinstance(spec, Mapping):
            if kind not in KINDS:
                raise ValueError(f"a dict spec needs kind= one of {', '.join(KINDS)}")
            return kind, json_format.ParseDict(dict(spec), KINDS[kind][0]())
        message_kind = _kind_of(spec)
        if kind is not None and kind != message_kind:
            raise ValueError(f"kind={kind!r} but the spec is a {type(spec).__name__}")
        return message_kind, spec

    def tune(
        self,
        spec: Any,
        *,
        kind: Optional[str] = None,
        display_name: str = "",
        labels: Optional[Mapping[str, str]] = None,
        request_id: Optional[str] = None,
        wait: bool = True,
        progress: Optional[Progress] = None,
        poll_s: float = 0.5,
        timeout_s: Optional[float] = None,
    ) -> Union[Result, "Operation"]:
        """Starts a study (StudyService.CreateStudy) and, with `wait`, waits for its result.

        `spec` is a scenario TOML path, a dict in the request's JSON form (with `kind`
        "formation", "gait", "mission" or "calibration") or a request message. `request_id`
        (default a fresh uuid4) makes a retried start idempotent: the same id returns the same
        operation. With `wait=False` returns the `Operation`; else waits (see `Operation.wait`,
        `progress`, `poll_s`, `timeout_s`) and returns its `Result`, raising `OperationError` if
        the study failed or was cancelled.
        """
        kind, message = self.request(spec, kind)
        create = pb.studies.CreateStudyRequest(
            request_id=request_id or str(uuid.uuid4()),
            display_name=display_name,
            labels=dict(labels or {}),
        )
        getattr(create, kind).CopyFrom(message)
        op = Operation(self, self.call(self.study_service.CreateStudy, create))
        if not wait:
            return op
        return op.wait(progress=progress, poll_s=poll_s, timeout_s=timeout_s)

    def simulate(self, request: "pb.swarmgear.SimulateRequest") -> "pb.swarmgear.SimulateResponse":
        """TuningService.Simulate: one run with given parameters (not a study)."""
        return self.call(self.tuning.Simulate, request)

    def operation(self, name: str) -> "Operation":
        """The operation `operations/{id}` (GetOperation)."""
        return Operation(self, self.call(self.operations.GetOperation, pb.operations.GetOperationRequest(name=name)))

    # ----------------------------------------------------------------------------- studies

    def studies(
        self,
        kind: Optional[Union[str, int]] = None,
        state: Optional[Union[str, int]] = None,
        labels: Optional[Mapping[str, str]] = None,
        *,
        page_size: int = 0,
    ) -> Iterator["pb.studies.Study"]:
        """Every study, newest first, filtered by kind ("formation", "sweep", "gait", "mission",
        "calibration" or the enum), state ("queued", "running", "succeeded", "failed",
        "cancelled" or the enum) and labels (all must match); iterates all pages."""
        request = pb.studies.ListStudiesRequest(
            page_size=page_size,
            kind=_enum(kind, _STUDY_KINDS, "kind"),
            state=_enum(state, _states(), "state"),
            labels=dict(labels or {}),
        )
        while True:
            page = self.call(self.study_service.ListStudies, request)
            yield from page.studies
            if not page.next_page_token:
                return
            request.page_token = page.next_page_token

    def study(self, name: Union[str, Result]) -> "pb.studies.Study":
        """One study (`studies/{id}`, or a Result's)."""
        return self.call(self.study_service.GetStudy, pb.studies.GetStudyRequest(name=_study_name(name)))

    def trials(
        self,
        name: Union[str, Result],
        *,
        state: Optional[Union[str, int]] = None,
        min_objective: Optional[float] = None,
        max_objective: Optional[float] = None,
        scope: Optional[int] = None,
        phase_prefix: str = "",
        order: str = "id",
        page_size: int = 0,
    ) -> Iterator["pb.studies.Trial"]:
        """A study's trials, filtered (state "complete"/"failed", objective range, scope, phase
        prefix), in `order` "id" (evaluation order) or "objective" (best first); all pages."""
        request = pb.studies.ListTrialsRequest(
            study=_study_name(name),
            page_size=page_size,
            state=_enum(state, {"complete": pb.studies.TRIAL_STATE_COMPLETE, "failed": pb.studies.TRIAL_STATE_FAILED}, "state"),
            phase_prefix=phase_prefix,
            order=_enum(order, {"id": pb.studies.TRIAL_ORDER_ID, "objective": pb.studies.TRIAL_ORDER_OBJECTIVE}, "order"),
        )
        if min_objective is not None:
            request.min_objective = min_objective
        if max_objective is not None:
            request.max_objective = max_objective
        if scope is not None:
            request.scope = scope
        while True:
            page = self.call(self.study_service.ListTrials, request)
            yield from page.trials
            if not page.next_page_token:
                return
            request.page_token = page.next_page_token

    def compare(self, a: Union[str, Result], b: Union[str, Result]) -> "pb.studies.CompareStudiesResponse":
        """Two studies side by side (best objectives, parameters, convergence, `better`)."""
        return self.call(
            self.study_service.CompareStudies,
            pb.studies.CompareStudiesRequest(a=_study_name(a), b=_study_name(b)),
        )

    def delete_study(self, name: Union[str, Result]) -> None:
        """Deletes a finished study and its trials (a running one is refused: cancel it first)."""
        self.call(self.study_service.DeleteStudy, pb.studies.DeleteStudyRequest(name=_study_name(name)))


class Operation:
    """A study's long-running operation (google.longrunning.Operation).

    `name` is `operations/{id}`, `done` whether it ended, `metadata` the decoded
    OperationMetadata (its `study`, `state`, `evaluations_done`, `evaluations_budget`, ...),
    `raw` the last Operation message.
    """

    def __init__(self, client: Client, raw: "pb.operations.Operation"):
        self._client = client
        self.raw = raw

    def __repr__(self) -> str:
        m = self.metadata
        return f"Operation({self.name!r}, done={self.done}, evaluations={m.evaluations_done}/{m.evaluations_budget})"

    @property
    def name(self) -> str:
        return self.raw.name

    @property
    def done(self) -> bool:
        return self.raw.done

    @property
    def metadata(self) -> "pb.studies.OperationMetadata":
        meta = pb.studies.OperationMetadata()
        if self.raw.HasField("metadata"):
            self.raw.metadata.Unpack(meta)
        return meta

    @property
    def study(self) -> str:
        return self.metadata.study

    def refresh(self) -> "Operation":
        """Re-reads the operation (GetOperation); returns self."""
        self.raw = self._client.call(self._client.operations.GetOperation, pb.operations.GetOperationRequest(name=self.name))
        return self

    def cancel(self) -> "Operation":
        """Asks the server to cancel (CancelOperation), then re-reads the operation; the study
        ends CANCELLED (a wait then raises OperationError with code CANCELLED)."""
        self._client.call(self._client.operations.CancelOperation, pb.operations.CancelOperationRequest(name=self.name))
        return self.refresh()

    def wait(
        self,
        *,
        progress: Optional[Progress] = None,
        timeout_s: Optional[float] = None,
        poll_s: float = 0.5,
    ) -> Result:
        """Waits for the operation with a loop of bounded WaitOperation calls and returns its
        `Result` (raises `OperationError` if it ended with an error, `TimeoutError` after
        `timeout_s`).

        Each wait lasts at most 5 s (`poll_s` when `progress` is given, so the callback sees the
        evaluations rise), and calls at least `poll_s` apart; `progress` receives the decoded
        OperationMetadata after each.
        """
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        bound = max(poll_s, 0.05) if progress is not None else WAIT_BOUND_S
        while not self.done:
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                raise TimeoutError(f"{self.name} not done after {timeout_s} s")
            wait_s = bound if deadline is None else max(min(bound, deadline - now), 0.05)
            request = pb.operations.WaitOperationRequest(name=self.name)
            request.timeout.FromNanoseconds(int(wait_s * 1e9))
            self.raw = self._client.call(self._client.operations.WaitOperation, request, timeout_s=wait_s + self._client.timeout_s)
            if progress is not None:
                progress(self.metadata)
            spent = time.monotonic() - now
            if not self.done and spent < poll_s:
                time.sleep(poll_s - spent)
        return self.result()

    def result(self) -> Result:
        """The finished operation's Result; OperationError if it failed; ValueError if not done."""
        if not self.done:
            raise ValueError(f"{self.name} is not done")
        meta = self.metadata
        if self.raw.WhichOneof("result") == "error":
            raise OperationError(self.name, meta.study, self.raw.error)
        type_name = self.raw.response.type_url.rsplit("/", 1)[-1]
        kind = _KIND_OF_RESPONSE.get(type_name)
        if kind is None:
            raise ValueError(f"{self.name}: unexpected response type {type_name!r}")
        response = KINDS[kind][1]()
        self.raw.response.Unpack(response)
        return Result(kind, response, self.name, meta)


class _Token(grpc.UnaryUnaryClientInterceptor, grpc.UnaryStreamClientInterceptor):
    """Adds `authorization: Bearer TOKEN` to every call."""

    def __init__(self, token: str):
        self._header = ("authorization", f"Bearer {token}")

    def _details(self, details):
        metadata = list(details.metadata or []) + [self._header]
        return _CallDetails(details.method, details.timeout, metadata, details.credentials,
                            getattr(details, "wait_for_ready", None), getattr(details, "compression", None))

    def intercept_unary_unary(self, continuation, details, request):
        return continuation(self._details(details), request)

    def intercept_unary_stream(self, continuation, details, request):
        return continuation(self._details(details), request)


class _CallDetails(grpc.ClientCallDetails):
    def __init__(self, method, timeout, metadata, credentials, wait_for_ready, compression):
        self.method = method
        self.timeout = timeout
        self.metadata = metadata
        self.credentials = credentials
        self.wait_for_ready = wait_for_ready
        self.compression = compression


def _read(value: Optional[PathOrBytes]) -> Optional[bytes]:
    if value is None or isinstance(value, bytes):
        return value
    with open(value, "rb") as f:
        return f.read()


def _kind_of(message: Any) -> str:
    for kind, (request, _) in KINDS.items():
        if isinstance(message, request):
            return kind
    raise TypeError(f"not a tuning request: {type(message).__name__} (want {', '.join(r.__name__ for r, _ in KINDS.values())})")


def _states() -> Dict[str, int]:
    return {
        "queued": pb.studies.STUDY_STATE_QUEUED,
        "running": pb.studies.STUDY_STATE_RUNNING,
        "succeeded": pb.studies.STUDY_STATE_SUCCEEDED,
        "failed": pb.studies.STUDY_STATE_FAILED,
        "cancelled": pb.studies.STUDY_STATE_CANCELLED,
    }


def _enum(value: Optional[Union[str, int]], names: Dict[str, int], what: str) -> int:
    if value is None:
        return 0
    if isinstance(value, int):
        return value
    try:
        return names[value.lower()]
    except KeyError:
        raise ValueError(f"{what} {value!r}: one of {', '.join(names)}") from None


def _study_name(value: Union[str, Result, "pb.studies.Study"]) -> str:
    if isinstance(value, Result):
        return value.study
    if isinstance(value, pb.studies.Study):
        return value.name
    return value
