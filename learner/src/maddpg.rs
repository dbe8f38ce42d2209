//! MADDPG (Lowe et al. 2017) as the paper trains it (sec. IV): for each UAV i a decentralised
//! actor μ_i(o_i) → a_i ∈ [−1, 1]³ (tanh head) and a centralised critic Q_i(x, a_1, …, a_N),
//! where x is the joint observations o_1..o_N (sec. IV-B; [`CriticInput`] says what x is).
//!
//! One update, on a batch of B rows drawn from the joint prioritized replay:
//!
//! 1. target actions a'_j = μ'_j(o'_j) of every agent (target actors);
//! 2. TD targets y_i = r_i + γ_row · Q'_i(x', a'_1, …, a'_N) (target critics). γ_row is the
//!    row's own discount (γ, or γ^m for an n-step row of m steps, whose r is then the
//!    window's discounted sum). Episodes end only by the time limit T, a truncation, so the
//!    target bootstraps through it;
//! 3. critic loss L_i = (1/B) Σ_b w_b (Q_i(x, a) − y_i)², w the PER importance weights; one
//!    clipped Adam step;
//! 4. actor loss J_i = −(1/B) Σ_b Q_i(x, a_1, …, μ_i(o_i), …, a_N), the other agents' actions
//!    from the batch, through the just-updated critic (plus any [`ActorLossTerm`]);
//! 5. one clipped Adam step of each actor, then Polyak targets θ' ← τθ + (1 − τ)θ' of every
//!    network;
//! 6. each row's new priority p = max_i |δ_i| + ε.

use crate::actor_loss::{ActorLossTerm, TermInput};
use crate::critic_input::{CriticInput, Plain};
use crate::optim::{Adam, clip_grad_norm};
use crate::replay::SampleBatch;
use rand::Rng;
use std::sync::Arc;
pub use uavnes_actor::actor_shape;
use uavnes_shared::config::{Config, MAX_UAVS};
use uavnes_shared::dims::ACTION_DIM;
use uavnes_shared::nn::{Cache, Head, HeadInit, Mlp, MlpShape, polyak};
use uavnes_shared::pool::Pool;
use uavnes_shared::transition::RowLayout;

/// Bound of the uniform init of both heads: DDPG's (Lillicrap et al. 2016, §7), so the first
/// actions sit near mid-range with tanh unsaturated and the first Q estimates near 0.
const HEAD_INIT: f32 = 3e-3;

/// The hyperparameters of the update, each named once (config `[maddpg]`, `[replay]`).
#[derive(Debug, Clone, PartialEq)]
pub struct Hyper {
    /// τ, Polyak rate of the targets.
    pub tau: f32,
    /// Adam's learning rates of μ_i and Q_i.
    pub actor_lr: f64,
    pub critic_lr: f64,
    /// Largest ‖∇‖₂ of one network's gradient.
    pub actor_grad_clip: f32,
    pub critic_grad_clip: f32,
    /// ε of the priority |δ| + ε.
    pub epsilon: f64,
}

impl Hyper {
    pub fn from_config(c: &Config) -> Hyper {
        let m = &c.maddpg;
        Hyper {
            tau: m.tau as f32,
            actor_lr: m.actor_lr,
            critic_lr: m.critic_lr,
            actor_grad_clip: m.actor_grad_clip as f32,
            critic_grad_clip: m.critic_grad_clip as f32,
            epsilon: c.replay.epsilon,
        }
    }
}

/// Q_i: (x, a_1..a_N) → R, ReLU hidden layers, linear head.
pub fn critic_shape(c: &Config, critic_input: usize) -> MlpShape {
    let mut sizes = vec![critic_input];
    sizes.extend(c.maddpg.critic_hidden.iter().map(|&h| h as usize));
    sizes.push(1);
    MlpShape {
        sizes,
        head: Head::Linear,
    }
}

/// One trained network (an actor μ or a critic Q), its Polyak target and its optimiser.
#[derive(Debug, Clone)]
pub struct TrainedNet {
    pub net: Mlp,
    pub target: Mlp,
    pub opt: Adam,
}

impl TrainedNet {
    fn new(net: Mlp, lr: f64) -> TrainedNet {
        TrainedNet {
            opt: Adam::new(net.n_params(), lr as f32),
            target: net.clone(),
            net,
        }
    }

    /// One clipped Adam step on `grad`.
    fn step(&mut self, grad: &mut [f32], clip: f32) {
        clip_grad_norm(grad, clip);
        self.opt.step(self.net.params_mut(), grad);
    }
}

/// Losses of one update, per agent: fixed-size (at most [`MAX_UAVS`] agents), so that an update
/// allocates nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateStats {
    n: usize,
    critic_loss: [f32; MAX_AGENTS],
    actor_loss: [f32; MAX_AGENTS],
    /// Mean of Q_i(x, a) over the batch.
    q_mean: [f32; MAX_AGENTS],
}

const MAX_AGENTS: usize = MAX_UAVS as usize;

impl Default for UpdateStats {
    fn default() -> Self {
        UpdateStats {
            n: 0,
            critic_loss: [0.0; MAX_AGENTS],
            actor_loss: [0.0; MAX_AGENTS],
            q_mean: [0.0; MAX_AGENTS],
        }
    }
}

impl UpdateStats {
    /// Appends one agent's losses.
    ///
    /// # Panics
    /// Past [`MAX_UAVS`] agents (the config refuses more UAVs).
    pub fn push(&mut self, critic_loss: f32, actor_loss: f32, q_mean: f32) {
        assert!(self.n < MAX_AGENTS, "more agents than MAX_UAVS");
        self.critic_loss[self.n] = critic_loss;
        self.actor_loss[self.n] = actor_loss;
        self.q_mean[self.n] = q_mean;
        self.n += 1;
    }

    pub fn critic_loss(&self) -> &[f32] {
        &self.critic_loss[..self.n]
    }

    pub fn actor_loss(&self) -> &[f32] {
        &self.actor_loss[..self.n]
    }

    pub fn q_mean(&self) -> &[f32] {
        &self.q_mean[..self.n]
    }
}

/// Why an update was refused: a batch that would train on garbage.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UpdateError {
    #[error("batch has {got} values, expected {rows} rows × {row_len}")]
    BatchShape {
        got: usize,
        rows: usize,
        row_len: usize,
    },
    #[error("non-finite {what} of agent {agent} in update {update}")]
    NonFinite {
        what: &'static str,
        agent: usize,
        update: u64,
    },
}

/// The learner's networks and the buffers one update reuses (no allocation once warm).
#[derive(Debug, Clone)]
pub struct Maddpg {
    pub layout: RowLayout,
    pub hyper: Hyper,
    /// μ_i, one per agent.
    pub actors: Vec<TrainedNet>,
    /// Q_i, one per agent.
    pub critics: Vec<TrainedNet>,
    pub updates: u64,
    critic_input: Box<dyn CriticInput>,
    /// The critic input's columns Q does not read.
    hidden_columns: Vec<usize>,
    actor_terms: Vec<Box<dyn ActorLossTerm>>,
    /// Threads that run the agents' steps 2–4 (1: the caller's alone).
    threads: usize,
    /// Kept between updates when `threads` > 1 (shared by clones, one broadcast at a time).
    pool: Option<Arc<Pool>>,
    buf: Buffers,
}

#[derive(Debug, Clone, Default)]
struct Buffers {
    /// The critics' inputs [x | a] and [x' | a'], B × width.
    x: Vec<f32>,
    x_next: Vec<f32>,
    obs: Vec<Vec<f32>>,
    next_obs: Vec<Vec<f32>>,
    rewards: Vec<Vec<f32>>,
    /// γ_row of each row.
    discounts: Vec<f32>,
    weights: Vec<f32>,
    actor_cache: Cache,
    /// Each agent's own buffers: agents' steps 2–4 share nothing else, so they may run on
    /// several threads.
    agents: Vec<AgentBuffers>,
}

/// What agent i's steps 2–4 write.
#[derive(Debug, Clone, Default)]
struct AgentBuffers {
    /// x with a_i = μ_i(o_i) (the actor step), μ_i(o_i) and Q_i of it.
    x_pi: Vec<f32>,
    a_new: Vec<f32>,
    q_pi: Vec<f32>,
    y: Vec<f32>,
    d_q: Vec<f32>,
    d_a: Vec<f32>,
    /// Scratch of critic inputs that need ∂Q/∂x over the whole row.
    d_x: Vec<f32>,
    td_abs: Vec<f32>,
    grad: Vec<f32>,
    /// ∂J_i/∂θ of the actor, stepped after every critic.
    actor_grad: Vec<f32>,
    actor_cache: Cache,
    critic_cache: Cache,
}

/// What every agent's steps 2–4 read.
struct Shared<'a> {
    input: &'a dyn CriticInput,
    hidden_columns: &'a [usize],
    hyper: &'a Hyper,
    x: &'a [f32],
    x_next: &'a [f32],
    obs: &'a [Vec<f32>],
    rewards: &'a [Vec<f32>],
    discounts: &'a [f32],
    weights: &'a [f32],
    update: u64,
}

/// Agent i's losses: (critic loss, mean Q, actor loss).
type AgentStats = (f32, f32, f32);

impl Maddpg {
    /// The paper's MADDPG: critics of `maddpg.critic_input`, no extra actor-loss term.
    pub fn new(c: &Config, layout: RowLayout, rng: &mut impl Rng) -> Maddpg {
        let input = Box::new(Plain::new(c.maddpg.critic_input, &layout));
        Maddpg::with_parts(c, layout, input, Vec::new(), rng)
    }

    /// With another critic input or extra actor-loss terms (the lab's seams).
    pub fn with_parts(
        c: &Config,
        layout: RowLayout,
        critic_input: Box<dyn CriticInput>,
        actor_terms: Vec<Box<dyn ActorLossTerm>>,
        rng: &mut impl Rng,
    ) -> Maddpg {
        let d = layout.dims;
        let hyper = Hyper::from_config(c);
        let hidden_columns = critic_input.hidden_columns();
        let (mut actors, mut critics) = (Vec::new(), Vec::new());
        // Agent after agent, actor then critic: one draw order from `rng`.
        for _ in 0..d.n_uavs {
            let actor =
                Mlp::with_head_init(actor_shape(c, d.obs), HeadInit::Uniform(HEAD_INIT), rng);
            actors.push(TrainedNet::new(actor, hyper.actor_lr));
            let mut q = Mlp::with_head_init(
                critic_shape(c, critic_input.width()),
                HeadInit::Uniform(HEAD_INIT),
                rng,
            );
            let (n_in, n_hidden) = (q.n_in(), q.layer(0).1.len());
            zero_input_columns(q.params_mut(), n_in, n_hidden, &hidden_columns);
            critics.push(TrainedNet::new(q, hyper.critic_lr));
        }
        Maddpg {
            layout,
            hyper,
            actors,
            critics,
            updates: 0,
            critic_input,
            hidden_columns,
            actor_terms,
            threads: 1,
            pool: None,
            buf: Buffers::default(),
        }
    }

    pub fn n_agents(&self) -> usize {
        self.critics.len()
    }

    /// Runs the agents' critic and actor steps on up to `threads` threads (at most one per
    /// agent). The result is the same bit for bit: each agent's arithmetic does not change,
    /// only which thread does it. Extra actor-loss terms (the lab's) keep one thread.
    pub fn set_threads(&mut self, threads: usize) {
        self.threads = threads.max(1);
        let used = self.threads.min(self.n_agents());
        self.pool = (used > 1).then(|| Arc::new(Pool::new(used)));
    }

    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Sets the learning rates (the schedule's value for the current episode).
    pub fn set_learning_rates(&mut self, actor_lr: f64, critic_lr: f64) {
        for a in &mut self.actors {
            a.opt.set_lr(actor_lr as f32);
        }
        for c in &mut self.critics {
            c.opt.set_lr(critic_lr as f32);
        }
    }

    /// Parameters of every actor network, agent after agent: what the weights service carries.
    pub fn actor_params(&self, out: &mut Vec<f32>) {
        out.clear();
        for a in &self.actors {
            out.extend_from_slice(a.net.params());
        }
    }

    pub fn actor_params_len(&self) -> usize {
        self.actors.iter().map(|a| a.net.n_params()).sum()
    }

    /// One MADDPG update on `batch`; writes each row's new priority (|δ| + ε, before α) into
    /// `priorities`. Refuses a batch that produced a non-finite loss (the first agent's in
    /// index order), leaving the actors and the failing agent's critic as they were; other
    /// critics may have stepped (the caller's [`crate::train::health`] restores them).
    pub fn update(
        &mut self,
        batch: &SampleBatch,
        priorities: &mut Vec<f64>,
    ) -> Result<UpdateStats, UpdateError> {
        let l = self.layout.clone();
        let d = l.dims;
        let (n, b, o) = (d.n_uavs, batch.len(), d.obs);
        if batch.rows.len() != b * l.len || batch.weights.len() != b {
            return Err(UpdateError::BatchShape {
                got: batch.rows.len(),
                rows: b,
                row_len: l.len,
            });
        }
        let input = &*self.critic_input;
        let xw = input.width();
        let buf = &mut self.buf;
        buf.x.resize(b * xw, 0.0);
        buf.x_next.resize(b * xw, 0.0);
        buf.obs.resize_with(n, Vec::new);
        buf.next_obs.resize_with(n, Vec::new);
        buf.rewards.resize_with(n, Vec::new);
        buf.agents.resize_with(n, AgentBuffers::default);
        buf.weights.clear();
        buf.weights.extend_from_slice(&batch.weights);
        buf.discounts.clear();
        for i in 0..n {
            buf.obs[i].resize(b * o, 0.0);
            buf.next_obs[i].resize(b * o, 0.0);
            buf.rewards[i].resize(b, 0.0);
            buf.agents[i].td_abs.resize(b, 0.0);
        }
        // The batch's columns: x, x', o_i, o'_i, r_i, γ_row.
        for (r, row) in batch.rows.chunks_exact(l.len).enumerate() {
            buf.discounts.push(row[l.discount]);
            input.current(&l, row, &mut buf.x[r * xw..(r + 1) * xw]);
            input.next(&l, row, &mut buf.x_next[r * xw..(r + 1) * xw]);
            for i in 0..n {
                buf.obs[i][r * o..(r + 1) * o].copy_from_slice(&row[l.agent_obs(i)]);
                buf.next_obs[i][r * o..(r + 1) * o].copy_from_slice(&row[l.agent_next_obs(i)]);
                buf.rewards[i][r] = row[l.reward.start + i];
            }
        }
        // 1. Target actions a'_j = μ'_j(o'_j) into x'.
        for j in 0..n {
            let a_next = self.actors[j]
                .target
                .forward(&buf.next_obs[j], b, &mut buf.actor_cache);
            input.put_actions(&mut buf.x_next, j, a_next);
        }
        let shared = Shared {
            input,
            hidden_columns: &self.hidden_columns,
            hyper: &self.hyper,
            x: &buf.x,
            x_next: &buf.x_next,
            obs: &buf.obs,
            rewards: &buf.rewards,
            discounts: &buf.discounts,
            weights: &buf.weights,
            update: self.updates,
        };
        // 2–4. Each agent's critic step and its actor's gradient.
        let pool = self.pool.as_deref().filter(|_| self.actor_terms.is_empty());
        let mut stats = UpdateStats::default();
        let chains = self
            .critics
            .iter_mut()
            .zip(&self.actors)
            .zip(&mut buf.agents)
            .enumerate()
            .map(|(i, ((critic, actor), ab))| Chain::new(i, critic, &actor.net, ab));
        if let Some(pool) = pool {
            let mut chains: Vec<Chain<'_>> = chains.collect();
            run_stages(&mut chains, &shared, pool);
            for c in chains {
                let (critic_loss, q_mean, actor_loss) = c.result()?;
                stats.push(critic_loss, actor_loss, q_mean);
            }
        } else {
            // One agent after another, nothing collected: on one thread the update allocates
            // only inside its GEMM products (matrixmultiply's packing buffers).
            let terms = &mut self.actor_terms;
            let mut first_error = None;
            for mut c in chains {
                while c.next_stage(&shared, terms) {}
                match c.result() {
                    Ok((critic_loss, q_mean, actor_loss)) => {
                        stats.push(critic_loss, actor_loss, q_mean)
                    }
                    Err(e) => {
                        first_error.get_or_insert(e);
                    }
                }
            }
            if let Some(e) = first_error {
                return Err(e);
            }
        }
        // 5. Each actor steps on its ∇J_i; then the Polyak targets.
        for (actor, ab) in self.actors.iter_mut().zip(&mut buf.agents) {
            actor.step(&mut ab.actor_grad, self.hyper.actor_grad_clip);
        }
        for t in self.actors.iter_mut().chain(&mut self.critics) {
            polyak(t.target.params_mut(), t.net.params(), self.hyper.tau);
        }
        // 6. Priorities max_i |δ_i| + ε.
        priorities.clear();
        for r in 0..b {
            let p = buf
                .agents
                .iter()
                .map(|a| a.td_abs[r])
                .fold(0.0f32, f32::max);
            priorities.push(f64::from(p) + self.hyper.epsilon);
        }
        self.updates += 1;
        Ok(stats)
    }
}

/// Agent i's steps 2–4 as three stages, each after the one before: its TD targets, its
/// critic step, its actor's gradient through the just-updated critic (into `ab.actor_grad`;
/// the actor steps in 5). Agents share nothing they write, so their stages may run on
/// different threads in any interleaving ([`run_stages`]) with the same arithmetic.
struct Chain<'a> {
    i: usize,
    critic: &'a mut TrainedNet,
    actor: &'a Mlp,
    ab: &'a mut AgentBuffers,
    /// Stages done: 0..=3.
    done: usize,
    critic_stats: (f32, f32),
    actor_loss: f32,
    error: Option<UpdateError>,
}

/// Stages per agent.
const STAGES: usize = 3;

impl<'a> Chain<'a> {
    fn new(i: usize, critic: &'a mut TrainedNet, actor: &'a Mlp, ab: &'a mut AgentBuffers) -> Self {
        Chain {
            i,
            critic,
            actor,
            ab,
            done: 0,
            critic_stats: (0.0, 0.0),
            actor_loss: 0.0,
            error: None,
        }
    }

    /// Runs the next stage; false when none is left. After an error the rest are skipped.
    fn next_stage(&mut self, sh: &Shared<'_>, terms: &mut [Box<dyn ActorLossTerm>]) -> bool {
        if self.done == STAGES {
            return false;
        }
        if self.error.is_none() {
            let r = match self.done {
                0 => {
                    self.targets(sh);
                    Ok(())
                }
                1 => self.fit(sh),
                _ => self.actor_gradient(sh, terms),
            };
            self.error = r.err();
        }
        self.done += 1;
        true
    }

    fn result(self) -> Result<AgentStats, UpdateError> {
        match self.error {
            Some(e) => Err(e),
            None => Ok((self.critic_stats.0, self.critic_stats.1, self.actor_loss)),
        }
    }

    /// 2. y_i = r_i + γ_row Q'_i(x', a').
    fn targets(&mut self, sh: &Shared<'_>) {
        let (ab, b) = (&mut *self.ab, sh.discounts.len());
        let q_next = self
            .critic
            .target
            .forward(sh.x_next, b, &mut ab.critic_cache);
        ab.y.clear();
        ab.y.extend_from_slice(q_next);
        for ((y, r), g) in ab.y.iter_mut().zip(&sh.rewards[self.i]).zip(sh.discounts) {
            *y = r + g * *y;
        }
    }

    /// 3. Critic step on (1/B) Σ w (Q − y)².
    fn fit(&mut self, sh: &Shared<'_>) -> Result<(), UpdateError> {
        let ab = &mut *self.ab;
        let Some(stats) = fit_critic(
            self.critic,
            (sh.x, &ab.y, sh.weights),
            sh.hyper.critic_grad_clip,
            &mut ab.critic_cache,
            (&mut ab.d_q, &mut ab.grad, &mut ab.td_abs),
            sh.hidden_columns,
        ) else {
            return Err(UpdateError::NonFinite {
                what: "critic loss",
                agent: self.i,
                update: sh.update,
            });
        };
        self.critic_stats = stats;
        Ok(())
    }

    /// 4. Actor: a_i = μ_i(o_i) in x, ascend Q_i: dJ_i/da_i = −(1/B) ∂Q_i/∂a_i, plus the extra
    ///    terms'.
    fn actor_gradient(
        &mut self,
        sh: &Shared<'_>,
        terms: &mut [Box<dyn ActorLossTerm>],
    ) -> Result<(), UpdateError> {
        let (i, b, input) = (self.i, sh.discounts.len(), sh.input);
        let (ab, critic, actor) = (&mut *self.ab, &*self.critic, self.actor);
        ab.a_new.clear();
        ab.a_new
            .extend_from_slice(actor.forward(&sh.obs[i], b, &mut ab.actor_cache));
        ab.x_pi.clear();
        ab.x_pi.extend_from_slice(sh.x);
        input.put_actions(&mut ab.x_pi, i, &ab.a_new);
        ab.q_pi.clear();
        ab.q_pi
            .extend_from_slice(critic.net.forward(&ab.x_pi, b, &mut ab.critic_cache));
        let actor_loss = -ab.q_pi.iter().sum::<f32>() / b as f32;
        if !actor_loss.is_finite() {
            return Err(UpdateError::NonFinite {
                what: "actor loss",
                agent: i,
                update: sh.update,
            });
        }
        ab.d_q.clear();
        ab.d_q.resize(b, -1.0 / b as f32);
        ab.d_a.resize(b * ACTION_DIM, 0.0);
        input.action_gradient(
            &critic.net,
            &mut ab.critic_cache,
            &ab.d_q,
            &ab.x_pi,
            i,
            (&mut ab.d_a, &mut ab.d_x),
        );
        let term = TermInput {
            agent: i,
            obs: &sh.obs[i],
            actions: &ab.a_new,
            q: &ab.q_pi,
            x: sh.x,
            critic: &critic.net,
            critic_input: input,
        };
        for t in terms.iter_mut() {
            t.add_action_gradient(&term, &mut ab.d_a);
        }
        ab.actor_grad.clear();
        ab.actor_grad.resize(actor.n_params(), 0.0);
        actor.backward(&mut ab.actor_cache, &ab.d_a, &mut ab.actor_grad, None);
        self.actor_loss = actor_loss;
        Ok(())
    }
}

/// Runs every chain's stages on the pool's threads (the caller is one). The tasks are taken in
/// stage-major order (every agent's targets, then every critic step, then every actor
/// gradient) from one counter; a task whose agent's previous stage is still running waits for
/// it on a condition variable. Stage-major order keeps both threads busy with three agents:
/// with agent-major tasks one thread would run two whole agents while the other idles.
fn run_stages(chains: &mut [Chain<'_>], sh: &Shared<'_>, pool: &Pool) {
    use std::sync::{Condvar, Mutex};
    let n = chains.len();
    let slots: Vec<Mutex<&mut Chain<'_>>> = chains.iter_mut().map(Mutex::new).collect();
    let stage_done = Condvar::new();
    let next = Mutex::new(0usize);
    let work = || {
        loop {
            let task = {
                let mut k = next.lock().expect("a worker panicked");
                let t = *k;
                *k += 1;
                t
            };
            if task >= STAGES * n {
                return;
            }
            let (stage, agent) = (task / n, task % n);
            let mut chain = slots[agent].lock().expect("a worker panicked");
            while chain.done < stage {
                chain = stage_done.wait(chain).expect("a worker panicked");
            }
            chain.next_stage(sh, &mut []);
            drop(chain);
            stage_done.notify_all();
        }
    };
    pool.broadcast(&work);
}

/// Zeroes the first-layer weights (or their gradients: `v` has the parameters' layout, W_1
/// first, n_out × n_in row-major) on the input columns `cols`, so the network does not read
/// them. Zero weights with zero gradients stay zero under Adam and Polyak averaging.
fn zero_input_columns(v: &mut [f32], n_in: usize, n_out: usize, cols: &[usize]) {
    if cols.is_empty() {
        return;
    }
    for row in v[..n_out * n_in].chunks_exact_mut(n_in) {
        for &c in cols {
            row[c] = 0.0;
        }
    }
}

/// Step 3 for one critic on inputs x, targets y and PER weights w: the loss
/// L = (1/B) Σ_b w_b (Q(x_b) − y_b)², its backward pass (dL/dQ = 2 w δ / B) and one clipped
/// Adam step, with |δ| written into `td_abs`. Returns (L, mean Q), or None without stepping
/// when L is not finite.
fn fit_critic(
    critic: &mut TrainedNet,
    (x, y, w): (&[f32], &[f32], &[f32]),
    clip: f32,
    cache: &mut Cache,
    (d_q, grad, td_abs): (&mut Vec<f32>, &mut Vec<f32>, &mut [f32]),
    hidden_columns: &[usize],
) -> Option<(f32, f32)> {
    let b = y.len();
    let q = critic.net.forward(x, b, cache);
    d_q.clear();
    let (mut loss, mut q_sum) = (0.0f32, 0.0f32);
    for r in 0..b {
        let delta = q[r] - y[r];
        td_abs[r] = delta.abs();
        loss += w[r] * delta * delta / b as f32;
        q_sum += q[r];
        d_q.push(2.0 * w[r] * delta / b as f32);
    }
    if !loss.is_finite() {
        return None;
    }
    grad.clear();
    grad.resize(critic.net.n_params(), 0.0);
    critic.net.backward(cache, d_q, grad, None);
    let (n_in, n_hidden) = (critic.net.n_in(), critic.net.layer(0).1.len());
    zero_input_columns(grad, n_in, n_hidden, hidden_columns);
    critic.step(grad, clip);
    Some((loss, q_sum / b as f32))
}
