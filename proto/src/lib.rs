//! The generated swarmgear.v1 contract: prost messages, the tonic client and server of
//! `TuningService`, and the encoded file descriptor set that server reflection serves.

pub mod convert;

/// The contract's packages, nested as their names are (the generated code refers to the
/// `google` packages by relative paths from `swarmgear::v1`).
pub mod swarmgear {
    /// Package `swarmgear.v1`, generated from `proto/swarmgear/v1/{swarmgear,studies}.proto`.
    pub mod v1 {
        #![allow(clippy::all, missing_debug_implementations)]
        tonic::include_proto!("swarmgear.v1");
    }
}

pub use swarmgear::v1;

/// The vendored standard Google APIs the contract uses: `google.longrunning` (operations and their
/// service) and `google.rpc.Status` (an operation's error).
pub mod google {
    /// Package `google.longrunning`, from `proto/google/longrunning/operations.proto`.
    pub mod longrunning {
        #![allow(clippy::all, missing_debug_implementations)]
        tonic::include_proto!("google.longrunning");
    }
    /// Package `google.rpc` (`Status` only), from `proto/google/rpc/status.proto`.
    pub mod rpc {
        #![allow(clippy::all, missing_debug_implementations)]
        tonic::include_proto!("google.rpc");
    }
}

/// The encoded `FileDescriptorSet` of the contract (imports included), for server reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/swarmgear_descriptor.bin"));

/// The fully qualified name of the service, as health checking and reflection report it.
pub const SERVICE_NAME: &str = "swarmgear.v1.TuningService";

/// The studies service's fully qualified name.
pub const STUDY_SERVICE_NAME: &str = "swarmgear.v1.StudyService";

/// The standard operations service's fully qualified name.
pub const OPERATIONS_SERVICE_NAME: &str = "google.longrunning.Operations";

#[cfg(test)]
mod tests {
    use prost::Message;

    use super::*;

    #[test]
    fn descriptor_set_names_the_service() {
        let set = prost_types::FileDescriptorSet::decode(FILE_DESCRIPTOR_SET).expect("descriptor decodes");
        let file = set.file.iter().find(|f| f.package() == "swarmgear.v1").expect("package present");
        let service = file.service.iter().find(|s| s.name() == "TuningService").expect("service present");
        let methods: Vec<&str> = service.method.iter().map(|m| m.name()).collect();
        for name in [
            "Simulate",
            "TuneFormation",
            "TuneFormationStream",
            "TuneGait",
            "TuneGaitStream",
            "TuneMission",
            "TuneMissionStream",
            "PlanPlacement",
            "CalibrateDrones",
        ] {
            assert!(methods.contains(&name), "{name} missing from {methods:?}");
        }
        let streaming: Vec<&str> =
            service.method.iter().filter(|m| m.server_streaming()).map(|m| m.name()).collect();
        assert_eq!(streaming, ["TuneFormationStream", "TuneGaitStream", "TuneMissionStream"]);
        assert_eq!(SERVICE_NAME, format!("{}.{}", file.package(), service.name()));
    }

    #[test]
    fn optional_fields_keep_presence() {
        // proto3 `optional` must survive as Option so that absence means "default".
        let profile = v1::SpeedProfile { v_max_m_s: None, a_max_m_s2: Some(0.0), dwell_s: None };
        let decoded = v1::SpeedProfile::decode(profile.encode_to_vec().as_slice()).expect("decodes");
        assert_eq!(decoded.a_max_m_s2, Some(0.0));
        assert_eq!(decoded.v_max_m_s, None);
    }
}
