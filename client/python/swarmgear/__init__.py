"""SwarmGear Tuner's Python client: tune drone-swarm formations and a walking leader's gait on a
swarmgear-server as durable studies.

    import swarmgear
    with swarmgear.connect("127.0.0.1:50051", token="...") as client:
        result = client.tune("examples/paper-square.toml")
        tracks = result.drone_schedule()      # {follower: DroneTrack(t, position, velocity)}

See README.md for the whole API.
"""

from . import pb
from .client import Client, Operation, connect
from .errors import (
    CliNotFoundError,
    Error,
    FieldViolation,
    OperationError,
    RpcError,
    ScenarioError,
    Violation,
)
from .results import DroneTrack, Result, ServoTrack
from .scenario import load_request

__version__ = "0.1.0"

__all__ = [
    "CliNotFoundError",
    "Client",
    "DroneTrack",
    "Error",
    "FieldViolation",
    "Operation",
    "OperationError",
    "Result",
    "RpcError",
    "ScenarioError",
    "ServoTrack",
    "Violation",
    "connect",
    "load_request",
    "pb",
]
