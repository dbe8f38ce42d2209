//! A rogue peer for the end-to-end tests (`tests/it/bad_input.rs`): `rogue_publisher --run ID
//! --config FILE --id I` joins a running training as actor I over iceoryx2 and sends it
//! malformed transition batches, one per kind of damage, then a well-formed batch with
//! non-finite rows, and prints what it sent as one JSON line. The learner must drop and count
//! each of them and train on.

use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match rogue(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("rogue_publisher: error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Joins as actor `--id`, sends one batch per kind of damage (and one valid batch with
/// non-finite rows), then prints what it sent as one JSON line and exits without a Leave.
fn rogue(args: &[String]) -> Result<(), Box<dyn std::error::Error>> {
    use std::time::Duration;
    use uavnes_shared::config::ConfigBuilder;
    use uavnes_wire::{
        ControlClient, MAX_ACTORS, NodeRole, RunId, SignalHandlingMode, TransitionHeader,
        TransitionPublisher, WireParams,
    };

    let arg = |name: &str| -> Result<&str, String> {
        let i = args
            .iter()
            .position(|a| a == name)
            .ok_or(format!("{name} missing"))?;
        args.get(i + 1)
            .map(String::as_str)
            .ok_or(format!("{name} needs a value"))
    };
    let run = RunId::new(arg("--run")?)?;
    let config = ConfigBuilder::new()
        .file(std::path::Path::new(arg("--config")?))?
        .build()?;
    let id: u32 = arg("--id")?.parse()?;
    let params =
        WireParams::from_config(&config, uavnes_shared::RowLayout::from_config(&config).len);
    let timeout = Duration::from_secs(10);
    let node =
        uavnes_wire::create_node_with(&run, NodeRole::Actor(id), SignalHandlingMode::Disabled)?;
    let ctl = ControlClient::open(&node, &run, &params)?;
    let tx = TransitionPublisher::create(&node, &run, id, &params)?;
    ctl.join(id, params.fingerprint, timeout)?;
    tx.wait_connected(timeout)?;
    let rows = params.max_batch_rows;
    let row_len = params.row_len;

    // (cause as `inspect` names it, what to do to the header)
    type Tamper = Box<dyn Fn(&mut TransitionHeader)>;
    let damage: Vec<(&str, Tamper)> = vec![
        (
            "format_version",
            Box::new(|h: &mut TransitionHeader| h.format_version += 1),
        ),
        (
            "fingerprint",
            Box::new(|h: &mut TransitionHeader| h.fingerprint ^= 0xdead),
        ),
        (
            "row_len",
            Box::new(|h: &mut TransitionHeader| h.row_len += 1),
        ),
        // More rows than the slice holds: reading them would run past the payload.
        (
            "payload_len",
            Box::new(|h: &mut TransitionHeader| h.rows += 1),
        ),
        (
            "payload_len",
            Box::new(|h: &mut TransitionHeader| h.rows = u32::MAX),
        ),
        (
            "actor_id",
            Box::new(|h: &mut TransitionHeader| h.actor_id = (h.actor_id + 1) % MAX_ACTORS as u32),
        ),
        (
            "actor_id",
            Box::new(|h: &mut TransitionHeader| h.actor_id = 9999),
        ),
        (
            "episodes",
            Box::new(|h: &mut TransitionHeader| h.episodes_finished = 99),
        ),
        (
            "episodes",
            Box::new(|h: &mut TransitionHeader| {
                h.episodes_finished = 1;
                h.episodes[0].coverage = f64::NAN;
            }),
        ),
    ];
    let mut sent = std::collections::BTreeMap::<&str, u64>::new();
    for (cause, tamper) in &damage {
        let out = tx.loan(rows)?.zeroed().send_tampered(0, tamper)?;
        if out.delivered {
            *sent.entry(cause).or_default() += 1;
        }
    }
    // A slice shorter than a full batch whose header claims a full one.
    let short = rows / 2;
    let out = tx
        .loan(short)?
        .zeroed()
        .send_tampered(0, |h| h.rows = rows as u32)?;
    if out.delivered {
        *sent.entry("payload_len").or_default() += 1;
    }
    // A well-formed batch with 3 rows holding NaN or an infinity: the learner drops those rows.
    let mut batch = tx.loan(rows)?.zeroed();
    batch.row_mut(0)[0] = f32::NAN;
    batch.row_mut(1)[row_len - 1] = f32::INFINITY;
    batch.row_mut(rows - 1)[row_len / 2] = f32::NEG_INFINITY;
    let nonfinite_delivered = batch.send(0, &[])?.delivered;
    let json = serde_json::json!({
        "rejected": sent,
        "nonfinite_rows": if nonfinite_delivered { 3 } else { 0 },
    });
    println!("{json}");
    Ok(())
}
