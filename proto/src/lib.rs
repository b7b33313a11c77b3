//! The generated swarmgear.v1 contract.
