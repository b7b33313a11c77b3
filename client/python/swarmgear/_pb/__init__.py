"""Generated gRPC stubs of the contract (built from proto/ at install time, never committed)."""
