//! The value network's half of a fused PPO minibatch step, on the update's thread or on a
//! second one.
//!
//! The two networks share no parameter and their losses are separate terms, so within a
//! minibatch step the value network's gather, forward, loss and backward need nothing from the
//! policy's. They meet at the global gradient norm, which is summed over the whole flat buffer in
//! one fixed order (so the value gradients are copied beside the policy's before it), and then
//! step their own parts of the buffer with the same clipping factor and Adam coefficients. Every
//! f32 operation is the one the single-threaded step does, so both give the same bits.
//!
//! With two threads the value network's half runs on a scoped thread for the update's duration,
//! the halves handing each other messages through [`Link`], which waits by spinning: a minibatch
//! step takes tens of microseconds, less than a sleeping thread takes to wake.

use super::flat_adam::{scale_gradients, AdamStep};
use super::mlp::{Mlp, MlpBuffers};
use super::objective::value_loss;
use crate::ppo::update::UpdateSettings;
use crate::train::batch::TrainingBatch;
use protocol::ParamLayout;
use std::collections::VecDeque;
use std::ops::Range;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Mutex, PoisonError};

/// What the policy's side tells the value network's after a minibatch's gradient norm: the
/// clipping factor, if any, and the step's Adam coefficients; `None` skips the step (a
/// non-finite norm).
#[derive(Debug, Clone, Copy)]
pub struct ValueStep {
    pub clip_scale: Option<f32>,
    pub adam: AdamStep,
}

/// The value network with its own part of the flat parameter buffer and of Adam's moments, and
/// every buffer its half of a minibatch step needs.
pub struct ValueWork<'a> {
    settings: &'a UpdateSettings,
    batch: &'a TrainingBatch,
    /// Offsets relative to `params`, the value network's part of the flat buffer.
    net: Mlp,
    params: &'a mut [f32],
    first_moments: &'a mut [f32],
    second_moments: &'a mut [f32],
    buffers: MlpBuffers,
    grad: Vec<f32>,
    obs_dim: usize,
    /// The epoch's order of the batch's rows; a minibatch is a range of it.
    order: Vec<u32>,
    obs: Vec<f32>,
    returns: Vec<f32>,
    old_values: Vec<f32>,
    d_values: Vec<f32>,
    /// The value loss of the last minibatch computed on this thread.
    last_loss: f32,
}

impl<'a> ValueWork<'a> {
    /// The value network's half for minibatches of up to `rows` samples of `batch`; `params`
    /// and the moments are the value network's part of the flat buffers.
    pub fn new(
        layout: &ParamLayout,
        settings: &'a UpdateSettings,
        batch: &'a TrainingBatch,
        rows: usize,
        params: &'a mut [f32],
        first_moments: &'a mut [f32],
        second_moments: &'a mut [f32],
    ) -> Self {
        let net = Mlp::value_alone(layout);
        let obs_dim = layout.obs_dim;
        Self {
            settings,
            batch,
            buffers: net.buffers(rows),
            net,
            grad: vec![0.0; params.len()],
            params,
            first_moments,
            second_moments,
            obs_dim,
            order: Vec::with_capacity(batch.rows),
            obs: vec![0.0; rows * obs_dim],
            returns: vec![0.0; rows],
            old_values: vec![0.0; rows],
            d_values: vec![0.0; rows],
            last_loss: f32::NAN,
        }
    }

    fn set_order(&mut self, order: &[u32]) {
        self.order.clear();
        self.order.extend_from_slice(order);
    }

    /// The minibatch `part` of the epoch's order: its rows gathered, the forward, the value
    /// loss (returned) and the backward into `self.grad`.
    fn compute(&mut self, part: Range<usize>) -> f32 {
        let obs_dim = self.obs_dim;
        let batch = self.batch;
        let n = part.len();
        for (slot, &index) in self.order[part].iter().enumerate() {
            let i = index as usize;
            self.obs[slot * obs_dim..(slot + 1) * obs_dim]
                .copy_from_slice(&batch.obs[i * obs_dim..(i + 1) * obs_dim]);
            self.returns[slot] = batch.returns[i];
            self.old_values[slot] = batch.old_values[i];
        }
        self.net
            .forward(self.params, &self.obs, n, &mut self.buffers);
        let loss = value_loss(
            self.settings,
            self.net.output(&self.buffers, n),
            &self.returns[..n],
            &self.old_values[..n],
            &mut self.d_values,
        );
        self.net.backward(
            self.params,
            &self.obs,
            n,
            &mut self.buffers,
            &self.d_values,
            &mut self.grad,
        );
        loss
    }

    /// Clips and steps the value network's parameters with its last gradients.
    fn apply(&mut self, step: ValueStep) {
        if let Some(scale) = step.clip_scale {
            scale_gradients(&mut self.grad, scale);
        }
        step.adam.apply(
            self.params,
            self.first_moments,
            self.second_moments,
            &self.grad,
        );
    }
}

/// The value network's half as the update's loop sees it, on this thread or another.
pub enum ValueSide<'w, 'a> {
    Here(Box<ValueWork<'a>>),
    Beside(&'w Link),
}

impl ValueSide<'_, '_> {
    /// The next epoch visits the batch's rows in `order`.
    pub fn begin_epoch(&mut self, order: &[u32]) {
        match self {
            ValueSide::Here(work) => work.set_order(order),
            ValueSide::Beside(link) => link.to_value.send(ToValue::Epoch(order.to_vec())),
        }
    }

    /// Starts the minibatch `part` of the epoch's order.
    pub fn start(&mut self, part: Range<usize>) {
        match self {
            ValueSide::Here(work) => work.last_loss = work.compute(part),
            ValueSide::Beside(link) => link.to_value.send(ToValue::Minibatch(part)),
        }
    }

    /// Waits for the started minibatch; its value loss, and its gradients copied into `grad`
    /// (the value network's part of the flat gradient).
    pub fn finish(&mut self, grad: &mut [f32]) -> f32 {
        match self {
            ValueSide::Here(work) => {
                grad.copy_from_slice(&work.grad);
                work.last_loss
            }
            ValueSide::Beside(link) => {
                let Some(done) = link.to_policy.receive(&link.value_gone) else {
                    panic!("the value network's thread ended in the middle of an update");
                };
                grad.copy_from_slice(&done.grad);
                *link
                    .lent_grad
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner) = Some(done.grad);
                done.value_loss
            }
        }
    }

    /// Steps the value network as the policy's side decided (`None`: skipped).
    pub fn apply(&mut self, step: Option<ValueStep>) {
        match self {
            ValueSide::Here(work) => {
                if let Some(step) = step {
                    work.apply(step);
                }
            }
            ValueSide::Beside(link) => link.to_value.send(ToValue::Apply(step)),
        }
    }
}

enum ToValue {
    Epoch(Vec<u32>),
    Minibatch(Range<usize>),
    Apply(Option<ValueStep>),
    Finish,
}

struct Done {
    value_loss: f32,
    grad: Vec<f32>,
}

/// The two halves' mailboxes, and whether either has gone (returned or panicked), so that the
/// other does not wait for it forever.
#[derive(Default)]
pub struct Link {
    to_value: Mailbox<ToValue>,
    to_policy: Mailbox<Done>,
    /// The value gradients' buffer while the policy's side holds its copy: handed back with
    /// the next minibatch, so that a step allocates nothing.
    lent_grad: Mutex<Option<Vec<f32>>>,
    policy_gone: AtomicBool,
    value_gone: AtomicBool,
}

impl Link {
    /// Runs the value network's half on this thread until the policy's side finishes.
    pub fn serve(&self, mut work: ValueWork<'_>) {
        let _leaving = Leaving(&self.value_gone);
        while let Some(message) = self.to_value.receive(&self.policy_gone) {
            match message {
                ToValue::Epoch(order) => work.set_order(&order),
                ToValue::Minibatch(part) => {
                    let value_loss = work.compute(part);
                    let mut grad = self
                        .lent_grad
                        .lock()
                        .unwrap_or_else(PoisonError::into_inner)
                        .take()
                        .unwrap_or_default();
                    grad.clear();
                    grad.extend_from_slice(&work.grad);
                    self.to_policy.send(Done { value_loss, grad });
                }
                ToValue::Apply(Some(step)) => work.apply(step),
                ToValue::Apply(None) => {}
                ToValue::Finish => return,
            }
        }
    }

    /// Tells the value network's half that the update is over.
    pub fn finish(&self) {
        self.to_value.send(ToValue::Finish);
    }

    /// A guard for the policy's side: when it goes, panicking included, the value network's
    /// half stops waiting.
    pub fn policy_side(&self) -> impl Drop + '_ {
        Leaving(&self.policy_gone)
    }
}

struct Leaving<'a>(&'a AtomicBool);

impl Drop for Leaving<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

/// A queue from one thread to another whose receiver spins, then yields, until a message
/// arrives or its sender has gone.
struct Mailbox<T> {
    queue: Mutex<VecDeque<T>>,
    pending: AtomicUsize,
}

impl<T> Default for Mailbox<T> {
    fn default() -> Self {
        Self {
            queue: Mutex::new(VecDeque::with_capacity(4)),
            pending: AtomicUsize::new(0),
        }
    }
}

/// Spins before each yield while waiting: a yield gives the core to any other runnable
/// thread (an actor, the evaluation), a spin does not.
const SPINS_BEFORE_YIELD: u32 = 1 << 12;

impl<T> Mailbox<T> {
    fn send(&self, message: T) {
        self.queue
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .push_back(message);
        self.pending.fetch_add(1, Ordering::Release);
    }

    /// The next message; `None` once `sender_gone` is set and nothing is left.
    fn receive(&self, sender_gone: &AtomicBool) -> Option<T> {
        let mut spins = 0u32;
        loop {
            if self.pending.load(Ordering::Acquire) > 0 {
                self.pending.fetch_sub(1, Ordering::AcqRel);
                return self
                    .queue
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner)
                    .pop_front();
            }
            // Read after `pending`: a sender sets its flag only after its last message.
            if sender_gone.load(Ordering::Acquire) && self.pending.load(Ordering::Acquire) == 0 {
                return None;
            }
            if spins < SPINS_BEFORE_YIELD {
                spins += 1;
                std::hint::spin_loop();
            } else {
                spins = 0;
                std::thread::yield_now();
            }
        }
    }
}
