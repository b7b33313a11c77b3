//! Structure-aware fuzz inputs for every `TuningService` request type, generated from the
//! contract's own descriptor set (so new fields are fuzzed without touching this file): random
//! messages biased to the dangerous corners (NaN, ±inf, 0, negative, 1e-300, 1e300, u32::MAX,
//! huge repeated fields, empty messages), valid requests with a few fields overwritten (protobuf's
//! merge rule: a later field wins), and raw byte mutations of both.
//!
//! Input `i` of seed `s` is a pure function of `(s, i)`, so a crash is reproduced (and saved) from
//! its index alone.

use std::collections::HashMap;

use prost::Message;
use prost_types::field_descriptor_proto::{Label, Type};
use prost_types::{DescriptorProto, FileDescriptorSet};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use swarmgear_proto::v1;
use swarmgear_tests::{paper_square, paper_square_simulate, star_setup};

/// The RPC an input is sent to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Method {
    Simulate,
    TuneFormation,
    TuneFormationStream,
    TuneGait,
    TuneGaitStream,
    TuneMission,
    TuneMissionStream,
    PlanPlacement,
    CalibrateDrones,
}

impl Method {
    /// Every method, in the service's order.
    pub const ALL: [Method; 9] = [
        Method::Simulate,
        Method::TuneFormation,
        Method::TuneFormationStream,
        Method::TuneGait,
        Method::TuneGaitStream,
        Method::TuneMission,
        Method::TuneMissionStream,
        Method::PlanPlacement,
        Method::CalibrateDrones,
    ];

    /// The method's name in the contract (also the corpus file prefix).
    pub fn name(self) -> &'static str {
        match self {
            Method::Simulate => "Simulate",
            Method::TuneFormation => "TuneFormation",
            Method::TuneFormationStream => "TuneFormationStream",
            Method::TuneGait => "TuneGait",
            Method::TuneGaitStream => "TuneGaitStream",
            Method::TuneMission => "TuneMission",
            Method::TuneMissionStream => "TuneMissionStream",
            Method::PlanPlacement => "PlanPlacement",
            Method::CalibrateDrones => "CalibrateDrones",
        }
    }

    /// The method named `name` (a corpus file prefix).
    pub fn from_name(name: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.name() == name)
    }

    /// The fully qualified request message type.
    fn request_type(self) -> &'static str {
        match self {
            Method::Simulate => ".swarmgear.v1.SimulateRequest",
            Method::TuneFormation | Method::TuneFormationStream => ".swarmgear.v1.TuneFormationRequest",
            Method::TuneGait | Method::TuneGaitStream => ".swarmgear.v1.TuneGaitRequest",
            Method::TuneMission | Method::TuneMissionStream => ".swarmgear.v1.TuneMissionRequest",
            Method::PlanPlacement => ".swarmgear.v1.PlanPlacementRequest",
            Method::CalibrateDrones => ".swarmgear.v1.CalibrateDronesRequest",
        }
    }
}

/// One fuzz input: the method and the encoded request.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Input {
    pub method: Method,
    pub bytes: Vec<u8>,
}

/// The contract's messages and enums by fully qualified name.
#[derive(Debug)]
pub struct Schema {
    messages: HashMap<String, DescriptorProto>,
    enums: HashMap<String, Vec<i32>>,
    bases: HashMap<Method, Vec<Vec<u8>>>,
}

/// Deepest message nesting generated; deeper message fields are sent empty.
const MAX_DEPTH: usize = 7;
/// Generation stops adding fields past this size (the server's message limit refuses more).
const SOFT_SIZE: usize = 2 << 20;

impl Schema {
    /// The schema of `swarmgear.v1` from the descriptor set the proto crate embeds.
    pub fn new() -> Schema {
        let set =
            FileDescriptorSet::decode(swarmgear_proto::FILE_DESCRIPTOR_SET).expect("descriptor set decodes");
        let mut schema = Schema { messages: HashMap::new(), enums: HashMap::new(), bases: base_requests() };
        for file in &set.file {
            let prefix = format!(".{}", file.package());
            for e in &file.enum_type {
                schema
                    .enums
                    .insert(format!("{prefix}.{}", e.name()), e.value.iter().map(|v| v.number()).collect());
            }
            for m in &file.message_type {
                schema.add_message(&prefix, m);
            }
        }
        schema
    }

    fn add_message(&mut self, prefix: &str, m: &DescriptorProto) {
        let name = format!("{prefix}.{}", m.name());
        for e in &m.enum_type {
            self.enums.insert(format!("{name}.{}", e.name()), e.value.iter().map(|v| v.number()).collect());
        }
        for nested in &m.nested_type {
            self.add_message(&name, nested);
        }
        self.messages.insert(name, m.clone());
    }

    /// Input `index` of the run seeded `seed`.
    pub fn input(&self, seed: u64, index: u64) -> Input {
        let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, index));
        let method = Method::ALL[rng.random_range(0..Method::ALL.len())];
        let ty = method.request_type();
        let base = || {
            let bases = &self.bases[&method];
            bases[(index as usize) % bases.len()].clone()
        };
        let mut bytes = match rng.random_range(0..100) {
            // A valid request with a few fields overwritten by dangerous values.
            0..45 => {
                let mut b = base();
                let presence = [0.05, 0.15, 0.3][rng.random_range(0..3)];
                self.message(&mut rng, ty, 0, presence, &mut b);
                b
            }
            // A random request.
            45..75 => {
                let mut b = Vec::new();
                self.message(&mut rng, ty, 0, 0.6, &mut b);
                b
            }
            // The empty request.
            75..80 => Vec::new(),
            // Raw mutations of a valid request.
            _ => base(),
        };
        if rng.random_bool(0.25) {
            mutate_bytes(&mut rng, &mut bytes);
        }
        Input { method, bytes }
    }

    /// Appends random fields of message `ty` to `out`, each present with probability `presence`.
    fn message(&self, rng: &mut ChaCha8Rng, ty: &str, depth: usize, presence: f64, out: &mut Vec<u8>) {
        let Some(desc) = self.messages.get(ty) else { return };
        if depth > MAX_DEPTH {
            return;
        }
        // Members of a real oneof: at most one is set (proto3 `optional` is a synthetic oneof
        // with one member and is treated as an ordinary field).
        let mut chosen_oneof: HashMap<i32, usize> = HashMap::new();
        for (k, oneof) in desc.oneof_decl.iter().enumerate() {
            let members: Vec<usize> = desc
                .field
                .iter()
                .enumerate()
                .filter(|(_, f)| f.oneof_index == Some(k as i32) && !f.proto3_optional())
                .map(|(i, _)| i)
                .collect();
            let _ = oneof;
            if !members.is_empty() && rng.random_bool(presence.max(0.3)) {
                chosen_oneof.insert(k as i32, members[rng.random_range(0..members.len())]);
            }
        }
        for (i, field) in desc.field.iter().enumerate() {
            if out.len() > SOFT_SIZE {
                return;
            }
            let in_real_oneof = field.oneof_index.is_some() && !field.proto3_optional();
            let set = if in_real_oneof {
                chosen_oneof.get(&field.oneof_index.unwrap_or(-1)) == Some(&i)
            } else {
                rng.random_bool(presence)
            };
            if !set {
                continue;
            }
            let number = field.number() as u64;
            let repeated = field.label() == Label::Repeated;
            let count = if repeated { repeat_count(rng, field.r#type() == Type::Message) } else { 1 };
            let ty = field.r#type();
            if repeated && is_packable(ty) && rng.random_bool(0.5) {
                let mut packed = Vec::new();
                for _ in 0..count {
                    self.scalar(rng, ty, field.type_name(), &mut packed);
                }
                key(out, number, 2);
                length_delimited(out, &packed);
                continue;
            }
            // Elements of a huge repeated message field are sparse, so the request stays bounded.
            let child_presence = if count > 64 { 0.05 } else { (presence * 0.9).max(0.2) };
            for _ in 0..count {
                if out.len() > SOFT_SIZE {
                    break;
                }
                match ty {
                    Type::Message => {
                        let mut child = Vec::new();
                        if rng.random_bool(0.9) {
                            self.message(rng, field.type_name(), depth + 1, child_presence, &mut child);
                        }
                        key(out, number, 2);
                        length_delimited(out, &child);
                    }
                    Type::String | Type::Bytes => {
                        key(out, number, 2);
                        let s = if ty == Type::String { string(rng).into_bytes() } else { bytes(rng) };
                        length_delimited(out, &s);
                    }
                    Type::Group => {}
                    _ => {
                        key(out, number, wire_type(ty));
                        self.scalar(rng, ty, field.type_name(), out);
                    }
                }
            }
        }
    }

    /// One scalar value of type `ty` (without its key).
    fn scalar(&self, rng: &mut ChaCha8Rng, ty: Type, type_name: &str, out: &mut Vec<u8>) {
        match ty {
            Type::Double => out.extend_from_slice(&double(rng).to_le_bytes()),
            Type::Float => out.extend_from_slice(&(double(rng) as f32).to_le_bytes()),
            Type::Fixed64 | Type::Sfixed64 => out.extend_from_slice(&int64(rng).to_le_bytes()),
            Type::Fixed32 | Type::Sfixed32 => out.extend_from_slice(&(uint32(rng)).to_le_bytes()),
            Type::Uint32 => varint(out, u64::from(uint32(rng))),
            Type::Int32 => varint(out, i64::from(uint32(rng) as i32) as u64),
            Type::Uint64 | Type::Int64 => varint(out, int64(rng)),
            Type::Sint32 | Type::Sint64 => {
                let v = int64(rng) as i64;
                varint(out, ((v << 1) ^ (v >> 63)) as u64);
            }
            Type::Bool => varint(out, u64::from(rng.random_bool(0.5))),
            Type::Enum => {
                let values = self.enums.get(type_name).map(Vec::as_slice).unwrap_or(&[]);
                let v = if values.is_empty() || rng.random_bool(0.1) {
                    [-1, 99, i32::MAX, i32::MIN][rng.random_range(0..4)]
                } else {
                    values[rng.random_range(0..values.len())]
                };
                varint(out, i64::from(v) as u64);
            }
            Type::String | Type::Bytes | Type::Message | Type::Group => {}
        }
    }
}

impl Default for Schema {
    fn default() -> Self {
        Schema::new()
    }
}

fn mix(seed: u64, index: u64) -> u64 {
    // splitmix64 of the pair: neighbouring indices give unrelated streams.
    let mut z = seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn is_packable(ty: Type) -> bool {
    !matches!(ty, Type::String | Type::Bytes | Type::Message | Type::Group)
}

fn wire_type(ty: Type) -> u64 {
    match ty {
        Type::Double | Type::Fixed64 | Type::Sfixed64 => 1,
        Type::Float | Type::Fixed32 | Type::Sfixed32 => 5,
        Type::String | Type::Bytes | Type::Message => 2,
        _ => 0,
    }
}

fn key(out: &mut Vec<u8>, number: u64, wire: u64) {
    varint(out, (number << 3) | wire);
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn length_delimited(out: &mut Vec<u8>, payload: &[u8]) {
    varint(out, payload.len() as u64);
    out.extend_from_slice(payload);
}

/// How many elements a repeated field gets: mostly a few, sometimes none, rarely very many.
fn repeat_count(rng: &mut ChaCha8Rng, message: bool) -> usize {
    match rng.random_range(0..100) {
        0..35 => 0,
        35..75 => rng.random_range(1..=4),
        75..90 => rng.random_range(5..=64),
        90..97 => rng.random_range(65..=2000),
        _ if message => rng.random_range(2000..=20_000),
        _ => rng.random_range(10_000..=200_000),
    }
}

const SPECIAL_F64: [f64; 20] = [
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    0.0,
    -0.0,
    1e-300,
    -1e-300,
    1e300,
    -1e300,
    f64::MAX,
    f64::MIN_POSITIVE,
    5e-324,
    1e-12,
    1e12,
    4e9,
    -1.0,
    1e5,
    1e-3,
    2.5,
    -1e12,
];

fn double(rng: &mut ChaCha8Rng) -> f64 {
    match rng.random_range(0..10) {
        0..5 => SPECIAL_F64[rng.random_range(0..SPECIAL_F64.len())],
        5..7 => rng.random_range(-2.0..2.0),
        7..9 => rng.random_range(0.0..50.0),
        _ => f64::from(rng.random_range(-5i32..=100)),
    }
}

fn uint32(rng: &mut ChaCha8Rng) -> u32 {
    const SPECIAL: [u32; 12] = [0, 1, 2, 3, 4, 64, 1000, 200_001, 65_535, 1 << 31, u32::MAX - 1, u32::MAX];
    match rng.random_range(0..10) {
        0..5 => SPECIAL[rng.random_range(0..SPECIAL.len())],
        _ => rng.random_range(0..16),
    }
}

fn int64(rng: &mut ChaCha8Rng) -> u64 {
    const SPECIAL: [u64; 8] = [0, 1, u64::MAX, i64::MAX as u64, i64::MIN as u64, 1 << 53, u32::MAX as u64, 7];
    match rng.random_range(0..10) {
        0..5 => SPECIAL[rng.random_range(0..SPECIAL.len())],
        5..7 => rng.next_u64(),
        _ => rng.random_range(0..32),
    }
}

fn string(rng: &mut ChaCha8Rng) -> String {
    match rng.random_range(0..12) {
        0..3 => String::new(),
        3 => "a".into(),
        4 => "cf1".into(),
        5 => "b".into(),
        6 => "\u{0}\u{1F600}é".into(),
        7 => "x".repeat(rng.random_range(100..=5000)),
        8 if rng.random_bool(0.2) => "y".repeat(100_000),
        _ => (0..rng.random_range(1..8)).map(|_| char::from(rng.random_range(b'a'..=b'z'))).collect(),
    }
}

fn bytes(rng: &mut ChaCha8Rng) -> Vec<u8> {
    (0..rng.random_range(0..16)).map(|_| rng.random()).collect()
}

/// Random edits of an encoding: flipped bits, overwritten, inserted, deleted and duplicated
/// ranges, truncation, and 0xFF runs (endless varints, huge lengths).
pub fn mutate_bytes(rng: &mut ChaCha8Rng, bytes: &mut Vec<u8>) {
    for _ in 0..rng.random_range(1..=6) {
        let len = bytes.len();
        match rng.random_range(0..7) {
            0 if len > 0 => {
                let i = rng.random_range(0..len);
                bytes[i] ^= 1 << rng.random_range(0..8);
            }
            1 if len > 0 => {
                let i = rng.random_range(0..len);
                bytes[i] = rng.random();
            }
            2 => {
                let i = rng.random_range(0..=len);
                let n = rng.random_range(1..=8);
                let insert: Vec<u8> = (0..n).map(|_| rng.random()).collect();
                bytes.splice(i..i, insert);
            }
            3 if len > 0 => {
                let i = rng.random_range(0..len);
                let j = rng.random_range(i..=len.min(i + 16));
                bytes.drain(i..j);
            }
            4 if len > 0 => {
                let i = rng.random_range(0..len);
                let j = rng.random_range(i..=len.min(i + 64));
                let copy = bytes[i..j].to_vec();
                let at = rng.random_range(0..=len);
                bytes.splice(at..at, copy);
            }
            5 if len > 0 => bytes.truncate(rng.random_range(0..len)),
            _ => {
                let i = rng.random_range(0..=len);
                bytes.splice(i..i, std::iter::repeat_n(0xFF, rng.random_range(1..=10)));
            }
        }
    }
}

/// Small valid requests for each method (the starting points of the merge mutations).
fn base_requests() -> HashMap<Method, Vec<Vec<u8>>> {
    let mut bases = HashMap::new();
    let simulate = vec![paper_square_simulate(1).encode_to_vec(), walk_simulate().encode_to_vec()];
    bases.insert(Method::Simulate, simulate);
    let formation = vec![formation_tuning().encode_to_vec()];
    bases.insert(Method::TuneFormation, formation.clone());
    bases.insert(Method::TuneFormationStream, formation);
    let gait = vec![gait_tuning().encode_to_vec()];
    bases.insert(Method::TuneGait, gait.clone());
    bases.insert(Method::TuneGaitStream, gait);
    let mission = vec![mission_tuning().encode_to_vec()];
    bases.insert(Method::TuneMission, mission.clone());
    bases.insert(Method::TuneMissionStream, mission);
    bases.insert(Method::PlanPlacement, vec![placement().encode_to_vec()]);
    bases.insert(Method::CalibrateDrones, vec![calibration().encode_to_vec()]);
    bases
}

fn budget(evaluations: u32) -> Option<v1::Budget> {
    Some(v1::Budget { evaluations: Some(evaluations), starts: Some(1), solver: 0 })
}

fn walk_simulate() -> v1::SimulateRequest {
    v1::SimulateRequest {
        scenario: Some(v1::simulate_request::Scenario::Walk(v1::WalkSimulation {
            walk: Some(v1::WalkScenario { distance_m: Some(0.3), ..Default::default() }),
            gait: None,
        })),
        seed: 1,
        include_trace: false,
    }
}

fn formation_tuning() -> v1::TuneFormationRequest {
    v1::TuneFormationRequest {
        leader: Some(paper_square()),
        swarm: Some(star_setup(3)),
        tuning: Some(v1::FormationTuning { budget: budget(8), ..Default::default() }),
        seed: 1,
        schedule: None,
    }
}

fn gait_tuning() -> v1::TuneGaitRequest {
    v1::TuneGaitRequest {
        walk: Some(v1::WalkScenario { distance_m: Some(0.3), trials: Some(1), ..Default::default() }),
        tuning: Some(v1::GaitTuning {
            gait_types: vec![v1::GaitType::ShoulderStep as i32],
            budget: budget(3),
            ..Default::default()
        }),
        seed: 1,
        schedule: None,
    }
}

fn mission_tuning() -> v1::TuneMissionRequest {
    let gait = gait_tuning();
    v1::TuneMissionRequest {
        walk: gait.walk,
        gait: gait.tuning,
        swarm: Some(star_setup(3)),
        formation: Some(v1::FormationTuning { budget: budget(8), ..Default::default() }),
        seed: 1,
        ..Default::default()
    }
}

fn placement() -> v1::PlanPlacementRequest {
    let p = |x: f64, y: f64| v1::Vec3 { x, y, z: 1.0 };
    v1::PlanPlacementRequest {
        problem: Some(v1::plan_placement_request::Problem::SafetyFilter(v1::SafetyFilterProblem {
            positions: vec![p(0.0, 0.0), p(0.5, 0.0), p(0.0, 0.5)],
            nominal_velocities: vec![p(0.5, 0.0), p(-0.5, 0.0), p(0.0, -0.5)],
            settings: Some(v1::SafetyFilterSettings {
                min_separation_m: 0.3,
                max_speed_m_s: 1.0,
                ..Default::default()
            }),
            period_s: 0.05,
        })),
        infeasible_as_status: false,
    }
}

fn calibration() -> v1::CalibrateDronesRequest {
    use swarmgear_optimizer::calibration::synthetic::{SyntheticDrone, linear_drone, synthetic_drone_log};
    let shape = SyntheticDrone { duration_s: 5.0, ..SyntheticDrone::default() };
    let log =
        synthetic_drone_log(&linear_drone(3.4, 0.6, 0.04), &shape, "a", "cf1", 1).expect("synthetic log");
    v1::CalibrateDronesRequest {
        logs: vec![swarmgear_proto::convert::flight_log_to_proto(&log)],
        seed: 1,
        ..Default::default()
    }
}
