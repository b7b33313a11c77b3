# Envoy in front of three swarmgear-server replicas: HTTP/2 upstream (gRPC), one request at a
# time balanced round-robin over the healthy replicas, each replica checked with the standard
# gRPC health protocol (grpc.health.v1.Health/Check for swarmgear.v1.TuningService), so a
# replica that stops or drains (it reports NOT_SERVING during its grace period) leaves the
# rotation. Calls are proxied, not retried: a study start is idempotent only with a request_id.
static_resources:
  listeners:
    - name: grpc
      address:
        socket_address: { address: 0.0.0.0, port_value: 50051 }
      filter_chains:
        - filters:
            - name: envoy.filters.network.http_connection_manager
              typed_config:
                "@type": type.googleapis.com/envoy.extensions.filters.network.http_connection_manager.v3.HttpConnectionManager
                stat_prefix: grpc
                codec_type: AUTO
                # Long-running calls (streaming tunings, WaitOperation) must not be cut.
                stream_idle_timeout: 3600s
                route_config:
                  virtual_hosts:
                    - name: swarmgear
                      domains: ["*"]
                      routes:
                        - match: { prefix: "/" }
                          route:
                            cluster: swarmgear
                            timeout: 0s
                http_filters:
                  - name: envoy.filters.http.router
                    typed_config:
                      "@type": type.googleapis.com/envoy.extensions.filters.http.router.v3.Router
  clusters:
    - name: swarmgear
      type: STRICT_DNS
      lb_policy: ROUND_ROBIN
      connect_timeout: 2s
      typed_extension_protocol_options:
        envoy.extensions.upstreams.http.v3.HttpProtocolOptions:
          "@type": type.googleapis.com/envoy.extensions.upstreams.http.v3.HttpProtocolOptions
          explicit_http_config:
            http2_protocol_options: {}
      health_checks:
        - timeout: 1s
          interval: 2s
          unhealthy_threshold: 2
          healthy_threshold: 1
          grpc_health_check:
            service_name: swarmgear.v1.TuningService
      load_assignment:
        cluster_name: swarmgear
        endpoints:
          - lb_endpoints:
              - endpoint: { address: { socket_address: { address: replica-1, port_value: 50051 } } }
              - endpoint: { address: { socket_address: { address: replica-2, port_value: 50051 } } }
              - endpoint: { address: { socket_address: { address: replica-3, port_value: 50051 } } }
