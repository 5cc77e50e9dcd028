//! Pins every payload's C layout to numbers written by hand from the C ABI rules.
//!
//! These numbers are the contract with C++ and Python peers: if a test here fails, the wire
//! format changed and the schema version (the `@N` type-name suffix) must change with it.

use iceoryx2::prelude::ZeroCopySend;
use ipc_schema::layout::Layout;
use ipc_schema::*;

/// Asserts size, alignment, and `(field, offset)` for every field, in order, with no hole.
fn check<T: Layout>(size: usize, align: usize, expected: &[(&str, usize)]) {
    assert_eq!(size_of::<T>(), size, "size of {}", T::C_NAME);
    assert_eq!(align_of::<T>(), align, "align of {}", T::C_NAME);
    let fields = T::fields();
    let got: Vec<(&str, usize)> = fields.iter().map(|f| (f.name, f.offset)).collect();
    assert_eq!(got, expected, "field offsets of {}", T::C_NAME);
    // No implicit padding anywhere: the fields tile the struct exactly.
    let mut end = 0;
    for f in &fields {
        assert_eq!(f.offset, end, "hole before {}.{}", T::C_NAME, f.name);
        end = f.offset + f.size;
    }
    assert_eq!(end, size, "tail padding in {}", T::C_NAME);
}

#[test]
fn stamp_and_event() {
    check::<Stamp>(16, 8, &[("data_time_us", 0), ("publish_time_ns", 8)]);
    check::<Event>(
        16,
        8,
        &[
            ("t_us", 0),
            ("x", 8),
            ("y", 10),
            ("polarity", 12),
            ("_pad", 13),
        ],
    );
}

#[test]
fn event_batch_header() {
    check::<EventBatchHeader>(
        56,
        8,
        &[
            ("stamp", 0),
            ("sequence", 16),
            ("first_time_us", 24),
            ("last_time_us", 32),
            ("dropped", 40),
            ("width", 48),
            ("height", 50),
            ("count", 52),
        ],
    );
}

#[test]
fn frame() {
    check::<Frame>(
        48 + 640 * 480 * 3,
        8,
        &[
            ("stamp", 0),
            ("sequence", 16),
            ("exposure_start_us", 24),
            ("exposure_end_us", 32),
            ("width", 40),
            ("height", 42),
            ("channels", 44),
            ("_pad", 45),
            ("data", 48),
        ],
    );
}

#[test]
fn truth() {
    check::<Truth>(
        72,
        8,
        &[
            ("stamp", 0),
            ("throw_id", 16),
            ("flags", 20),
            ("x_px", 24),
            ("y_px", 28),
            ("x_m", 32),
            ("y_m", 40),
            ("z_m", 48),
            ("crossing_time_us", 56),
            ("crossing_y_px", 64),
            ("crossing_z_m", 68),
        ],
    );
}

#[test]
fn track_sample() {
    check::<TrackSample>(
        56,
        8,
        &[
            ("stamp", 0),
            ("sequence", 16),
            ("trajectory_id", 24),
            ("sampling", 28),
            ("flags", 29),
            ("_pad", 30),
            ("t_us", 32),
            ("dt_us", 40),
            ("x_px", 48),
            ("y_px", 52),
        ],
    );
}

#[test]
fn prediction() {
    check::<Prediction>(
        72,
        8,
        &[
            ("stamp", 0),
            ("sequence", 16),
            ("track_sequence", 24),
            ("trajectory_id", 32),
            ("generation", 36),
            ("t_f_us", 40),
            ("model_id", 48),
            ("y_f_px", 56),
            ("gamma", 60),
            ("compute_ns", 64),
            ("_pad", 68),
        ],
    );
}

#[test]
fn robot_command_state_outcome() {
    check::<RobotCommand>(
        56,
        8,
        &[
            ("stamp", 0),
            ("sequence", 16),
            ("trajectory_id", 24),
            ("strategy", 28),
            ("kind", 29),
            ("_pad", 30),
            ("target_z_m", 32),
            ("start_time_us", 40),
            ("arrival_time_us", 48),
        ],
    );
    check::<RobotState>(
        168,
        8,
        &[
            ("stamp", 0),
            ("sequence", 16),
            ("q", 24),
            ("dq", 80),
            ("gripper_z_m", 136),
            ("gripper_vz_mps", 144),
            ("status", 152),
            ("limit_flags", 156),
            ("trajectory_id", 160),
            ("_pad", 164),
        ],
    );
    check::<Outcome>(
        56,
        8,
        &[
            ("stamp", 0),
            ("throw_id", 16),
            ("trajectory_id", 20),
            ("hit", 24),
            ("_pad", 25),
            ("error_z_m", 32),
            ("ball_z_m", 40),
            ("gripper_z_m", 48),
        ],
    );
}

#[test]
fn health() {
    check::<Health>(
        72,
        8,
        &[
            ("stamp", 0),
            ("pid", 16),
            ("generation", 20),
            ("service", 24),
            ("state", 25),
            ("_pad", 26),
            ("received", 32),
            ("published", 40),
            ("dropped", 48),
            ("errors", 56),
            ("beats", 64),
        ],
    );
}

#[test]
fn ping() {
    check::<Ping>(
        64,
        8,
        &[("stamp", 0), ("sequence", 16), ("fill", 24), ("fill2", 56)],
    );
}

#[test]
fn swap_order() {
    check::<SwapOrder>(
        40,
        8,
        &[
            ("stamp", 0),
            ("old_generation", 16),
            ("new_generation", 20),
            ("handover_sequence", 24),
            ("phase", 32),
            ("_pad", 36),
        ],
    );
}

#[test]
fn control_request() {
    check::<ControlRequest>(
        272,
        8,
        &[
            ("sequence", 0),
            ("command", 8),
            ("service", 9),
            ("_pad", 10),
            ("arg", 16),
        ],
    );
    let mut r = ControlRequest::default();
    assert!(r.set_arg("model=/x/y.safetensors"));
    assert_eq!(r.arg_text().as_deref(), Some("model=/x/y.safetensors"));
    assert!(!r.set_arg(&"a".repeat(257)), "too long");
}

#[test]
fn type_names_are_namespaced_and_versioned() {
    // SAFETY: reading a type name has no precondition.
    let names = unsafe {
        [
            <Event as ZeroCopySend>::type_name(),
            <EventBatchHeader as ZeroCopySend>::type_name(),
            <Frame as ZeroCopySend>::type_name(),
            <Truth as ZeroCopySend>::type_name(),
            <TrackSample as ZeroCopySend>::type_name(),
            <Prediction as ZeroCopySend>::type_name(),
            <RobotCommand as ZeroCopySend>::type_name(),
            <RobotState as ZeroCopySend>::type_name(),
            <Outcome as ZeroCopySend>::type_name(),
            <Health as ZeroCopySend>::type_name(),
            <Ping as ZeroCopySend>::type_name(),
            <ControlRequest as ZeroCopySend>::type_name(),
            <SwapOrder as ZeroCopySend>::type_name(),
        ]
    };
    let suffix = format!("@{SCHEMA_VERSION}");
    for n in names {
        assert!(n.starts_with("evcatch::") && n.ends_with(&suffix), "{n}");
    }
    let mut unique = names.to_vec();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), names.len());
}

#[test]
fn readme_documents_the_current_layout() {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md"))
        .expect("ipc-schema/README.md exists");
    assert!(
        readme.contains(&ipc_schema::channels::qos_markdown()),
        "ipc-schema/README.md has a stale channel table: regenerate it with `evcatch schema --write ipc-schema/README.md`"
    );
    let generated = layout_markdown();
    assert!(
        readme.contains(&generated),
        "ipc-schema/README.md is stale: regenerate it with `evcatch schema --write ipc-schema/README.md`"
    );
}

#[test]
fn wire_enums_round_trip_and_reject_unknown() {
    for s in Sampling::ALL {
        assert_eq!(Sampling::try_from(*s as u8), Ok(*s));
        assert_eq!(Sampling::from_name(s.as_str()), Some(*s));
    }
    assert!(Sampling::try_from(200).is_err());
    assert!(ServiceKind::try_from(6).is_err());
    assert_eq!(
        Strategy::from_name("closed-loop"),
        Some(Strategy::ClosedLoop)
    );
}
