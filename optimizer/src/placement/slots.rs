//! Formation slot placement (SPEC §5).
