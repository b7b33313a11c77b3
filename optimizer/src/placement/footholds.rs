//! Foothold placement (SPEC §5).
