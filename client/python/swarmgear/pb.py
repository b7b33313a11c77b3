"""The contract's generated message modules, package-local.

- `swarmgear.pb.swarmgear`: `swarmgear.v1` TuningService messages (`TuneFormationRequest`, ...).
- `swarmgear.pb.studies`: `swarmgear.v1` StudyService messages (`Study`, `OperationMetadata`, ...).
- `swarmgear.pb.operations`: `google.longrunning` (`Operation`, `WaitOperationRequest`, ...).
- `swarmgear.pb.status`: `google.rpc.Status`.
- `swarmgear.pb.error_details`: `google.rpc.BadRequest`, `PreconditionFailure`, `QuotaFailure`.

The descriptors live in the package's own pool (`swarmgear.pb.POOL`), so they coexist with
googleapis-common-protos; pass `descriptor_pool=swarmgear.pb.POOL` to `json_format.MessageToDict`
for an `Operation`'s `Any` fields.
"""

from ._pb._pool import POOL
from ._pb.google.longrunning import operations_pb2 as operations
from ._pb.google.longrunning import operations_pb2_grpc as operations_grpc
from ._pb.google.rpc import error_details_pb2 as error_details
from ._pb.google.rpc import status_pb2 as status
from ._pb.swarmgear.v1 import studies_pb2 as studies
from ._pb.swarmgear.v1 import studies_pb2_grpc as studies_grpc
from ._pb.swarmgear.v1 import swarmgear_pb2 as swarmgear
from ._pb.swarmgear.v1 import swarmgear_pb2_grpc as swarmgear_grpc

__all__ = [
    "POOL",
    "error_details",
    "operations",
    "operations_grpc",
    "status",
    "studies",
    "studies_grpc",
    "swarmgear",
    "swarmgear_grpc",
]
