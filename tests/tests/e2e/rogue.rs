//! Malformed messages at run time: a batch the learner must refuse, published by a process that
//! speaks the protocol but lies in its payload.

use e2e::*;
use protocol::ports::RunServices;
use protocol::transport::{create_node, event_id, iceoryx_config};
use protocol::{EnvId, EventKind, RolloutHeader, RolloutLayout, RunNames, PROTOCOL_VERSION};
use std::time::{Duration, Instant};

/// A batch of the current version with a NaN reward is discarded, counted in
/// `system/batches_discarded` and logged with the reason; training goes on to its budget.
#[test]
fn nan_batch_is_discarded_and_counted() {
    let run_id = run_id("rogue");
    let dir = scratch_dir();
    let run_dir = dir.join("run");
    let args = [
        "--actors",
        "1",
        "--total-steps",
        "102400",
        "--run-id",
        &run_id,
        "--run-dir",
        run_dir.to_str().unwrap(),
        "--progress",
        "never",
    ];
    let (learner, out, err) = spawn_logged(&learner_bin(), &args, &dir, "learner");
    wait_for_line(&err, "actor admitted", Duration::from_secs(60));
    {
        let names = RunNames::new(&run_id).unwrap();
        let config = iceoryx_config(&names).unwrap();
        let node = create_node(&config, "rogue").unwrap();
        let services = RunServices::open(&node, &names, 0).unwrap();
        let weights = services.weights_subscriber().unwrap();
        let notifier = services.to_learner_notifier().unwrap();
        let steps = 2048; // N·T = 2048 with one actor
        let layout = RolloutLayout::new(EnvId::PendulumSwingup, steps);
        let publisher = services.rollout_publisher(layout.len()).unwrap();
        // Each time a version is broadcast, answer it at once with a poisoned batch; the real
        // actor needs a few milliseconds to collect, so one of these arrives first.
        let start = Instant::now();
        loop {
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "the poisoned batch was never judged"
            );
            let Some(weights_sample) = weights.receive().unwrap() else {
                std::thread::sleep(Duration::from_millis(1));
                continue;
            };
            let asked = *weights_sample.user_header();
            drop(weights_sample);
            let mut sample = publisher.loan_slice(layout.len()).unwrap();
            layout.view_mut(sample.payload_mut()).unwrap().rewards[3] = f32::NAN;
            *sample.user_header_mut() = RolloutHeader {
                protocol_version: PROTOCOL_VERSION,
                run_tag: names.tag(),
                actor_id: 0,
                policy_version: asked.policy_version,
                batch: asked.batch,
                env_code: EnvId::PendulumSwingup as u32,
                obs_dim: 5,
                act_dim: 1,
                steps: steps as u32,
                envs: 1,
                pid: std::process::id(),
                node_id: node.id().value(),
                ..RolloutHeader::default()
            };
            sample.send().unwrap();
            notifier
                .notify_with_custom_event_id(event_id(EventKind::RolloutReady))
                .unwrap();
            let log = std::fs::read_to_string(&err).unwrap_or_default();
            if log.contains("non-finite value in rewards at index 3") {
                break;
            }
        }
    }
    let finished = wait_with_timeout(learner, Duration::from_secs(120), &out, &err);
    assert!(finished.status.success(), "{}", finished.stderr);
    let last = read_metrics(&run_dir).pop().unwrap();
    assert_eq!(last["global_step"], 102400);
    assert!(
        last["system/batches_discarded"].as_u64().unwrap() >= 1,
        "{last}"
    );
    assert_no_leftovers(&run_id);
}
