"""The package's own descriptor pool.

The contract vendors trimmed copies of `google/longrunning/operations.proto` and
`google/rpc/status.proto`; registered in protobuf's default pool they would clash with
googleapis-common-protos' fuller copies (same file names, different contents). The generated
modules register here instead, with the well-known types they import.
"""

from google.protobuf import any_pb2, descriptor_pool, duration_pb2, empty_pb2, timestamp_pb2

POOL = descriptor_pool.DescriptorPool()
for _module in (any_pb2, duration_pb2, empty_pb2, timestamp_pb2):
    POOL.AddSerializedFile(_module.DESCRIPTOR.serialized_pb)
