//! MADDPG with centralised critics and decentralised actors (Lowe et al. 2017; the paper's
//! sec. IV), readable top to bottom, in the style of CleanRL.
//!
//! For each UAV i: an actor μ_i(o_i) → a_i ∈ [−1, 1]³ (tanh head) that sees only its own
//! observation, and a critic Q_i(s, a_1, …, a_N) that sees the global state (or, as a setting, the
//! joint observations o_1..o_N) and every action. With `maddpg.share_actor` every μ_i is one
//! network μ (parameter sharing: the UAVs are alike and o_i is agent-relative); the
//! [`ActorMap`] says which network agent i acts with, and every step below goes through it.
//! One update, on a batch B drawn from the joint prioritized replay:
//!
//! 1. a'_j = μ'_j(o'_j) for every j (target actors); with `target_noise` σ̃ > 0,
//!    + clip(N(0, σ̃²), −c, c), kept in [−1, 1] (TD3's target policy smoothing);
//! 2. y_i = r_i + γ·Q'_i(s', a'_1, …, a'_N) (target critics); with `twin_critics`,
//!    y_i = r_i + γ·min(Q'_i¹, Q'_i²), and both critics learn it (TD3's clipped double Q);
//!    with `advantage_learning` α > 0, y_i −= α·(Q'_i(s, a_i ← μ'_i(o_i)) − Q'_i(s, a))
//!    (Baird 1999's advantage learning, which widens the gap between actions). γ is the
//!    row's own γ_row: γ^{k·m} for a row of m decisions of k steps (`action_repeat` k,
//!    `n_step` n ≥ m; r is then the window's discounted sum and s' its end). Episodes end only
//!    by the time limit T, a truncation: the target bootstraps through it (the state carries
//!    no clock);
//! 3. critic loss L_i = (1/B) Σ_b w_b (Q_i(s, a) − y_i)², w the PER importance weights;
//! 4. actor loss J_i = −(1/B) Σ_b Q_i(s, a_1, …, μ_i(o_i), …, a_N) (+ λ·(1/B)Σ_b ‖μ_i(o_i)‖²
//!    when `action_l2` > 0), the other agents' actions from the batch (or, with
//!    `partner_actions = current`, from their current policies μ_j(o_j), as FACMAC does),
//!    through the just-updated critic; with `teacher_weight` λ_T > 0, + λ_T·(1/B)Σ_b
//!    m_b‖μ_i(o_i) − T(o_i)‖² towards the claim teacher T, m_b = 1 where
//!    Q_i(…, T(o_i), …) > Q_i(…, μ_i(o_i), …) (the Q-filter of Nair et al. 2018: the teacher
//!    pulls only where the critic rates it better);
//! 5. gradients clipped to a norm, Adam steps, Polyak targets θ' ← τθ + (1 − τ)θ'; with
//!    `policy_delay` d > 1, steps 4–5 run on every d-th update only (TD3's delay). A shared μ
//!    takes the mean of its N agents' ∇J_i, then one clip and one Adam step: the mean, not the
//!    sum, so `actor_grad_clip` and `action_l2` keep the scale they have for one agent's loss
//!    (Adam itself is blind to the factor; the clip is not);
//! 6. new priority of each row: max_i |δ_i| + ε (or the mean over i, a setting).
//!
//! With `critic_afterstate`, every critic input is envsim's afterstate row [o_1..o_N moved by
//! the actions | speeds and closeness | a] instead of [o | a], rebuilt wherever an action is
//! put in (targets a', μ_i(o_i), the teacher's T), and the critics' first layers hold 0 on the
//! raw velocities; ∂Q/∂a_i in step 4 then adds the part through the moved positions and the
//! features (`Afterstate::chain`).

use crate::optim::{Adam, clip_grad_norm};
use crate::replay::SampleBatch;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use uavnes_envsim::afterstate::Afterstate;
use uavnes_envsim::claim::ClaimTeacher;
use uavnes_shared::ActorMap;
use uavnes_shared::config::{Config, CriticInput, PartnerActions, PriorityReduce};
use uavnes_shared::dims::ACTION_DIM;
use uavnes_shared::nn::{Cache, Head, HeadInit, Mlp, MlpShape, Norm, polyak};
use uavnes_shared::streams::{StreamRng, mix64};
use uavnes_shared::transition::RowLayout;

/// Bound of the uniform init of both heads.
const HEAD_INIT: f32 = 3e-3;

/// The hyperparameters of the update, each named once (config `[maddpg]`).
#[derive(Debug, Clone, PartialEq)]
pub struct Hyper {
    pub critic_input: CriticInput,
    /// τ, Polyak rate.
    pub tau: f32,
    pub actor_lr: f64,
    pub critic_lr: f64,
    pub actor_grad_clip: f32,
    pub critic_grad_clip: f32,
    /// λ of the λ·mean‖a_i‖² actor penalty.
    pub action_l2: f32,
    pub partner_actions: PartnerActions,
    /// λ_T at update 0, and the update at which it has fallen to 0 (0: never).
    pub teacher_weight: f32,
    pub teacher_until_update: u64,
    /// σ̃ and c of the target policy smoothing, d of the delayed policy updates.
    pub target_noise: f32,
    pub target_noise_clip: f32,
    pub policy_delay: u64,
    /// α of advantage learning (0: off).
    pub advantage_learning: f32,
    pub priority: PriorityReduce,
    /// ε of the priority |δ| + ε.
    pub epsilon: f64,
}

impl Hyper {
    pub fn from_config(c: &Config) -> Hyper {
        let m = &c.maddpg;
        Hyper {
            critic_input: m.critic_input,
            tau: m.tau as f32,
            actor_lr: m.actor_lr,
            critic_lr: m.critic_lr,
            actor_grad_clip: m.actor_grad_clip as f32,
            critic_grad_clip: m.critic_grad_clip as f32,
            action_l2: m.action_l2 as f32,
            partner_actions: m.partner_actions,
            teacher_weight: m.teacher_weight as f32,
            teacher_until_update: m.teacher_until_update,
            target_noise: m.target_noise as f32,
            target_noise_clip: m.target_noise_clip as f32,
            policy_delay: u64::from(m.policy_delay),
            advantage_learning: m.advantage_learning as f32,
            priority: m.priority,
            epsilon: c.replay.epsilon,
        }
    }

    /// λ_T at update `u`.
    pub fn teacher_weight_at(&self, u: u64) -> f32 {
        match self.teacher_until_update {
            0 => self.teacher_weight,
            end => self.teacher_weight * (1.0 - u as f32 / end as f32).max(0.0),
        }
    }
}

/// The shapes of μ_i and Q_i.
pub fn actor_shape(c: &Config, obs_dim: usize) -> MlpShape {
    let mut sizes = vec![obs_dim];
    sizes.extend(c.maddpg.actor_hidden.iter().map(|&h| h as usize));
    sizes.push(ACTION_DIM);
    MlpShape {
        sizes,
        head: Head::Tanh,
        norm: Norm::None,
    }
}

pub fn critic_shape(c: &Config, critic_input: usize) -> MlpShape {
    let mut sizes = vec![critic_input];
    sizes.extend(c.maddpg.critic_hidden.iter().map(|&h| h as usize));
    sizes.push(1);
    MlpShape {
        sizes,
        head: Head::Linear,
        norm: if c.maddpg.critic_layer_norm {
            Norm::Layer
        } else {
            Norm::None
        },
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

/// Losses of one update, per agent.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct UpdateStats {
    pub critic_loss: Vec<f32>,
    pub actor_loss: Vec<f32>,
    /// Mean of Q_i(s, a) over the batch.
    pub q_mean: Vec<f32>,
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
    /// Which of `actors` each agent acts with.
    pub actor_map: ActorMap,
    /// The actor networks, `actor_map.n_nets()` of them.
    pub actors: Vec<TrainedNet>,
    /// Q_i, one per agent.
    pub critics: Vec<TrainedNet>,
    /// Q_i², one per agent with `twin_critics`, else none.
    pub critics2: Vec<TrainedNet>,
    pub updates: u64,
    /// T of the λ_T term (Some when o_i carries the claim).
    teacher: Option<ClaimTeacher>,
    /// The critics' afterstate map (`critic_afterstate`), applied wherever an action enters
    /// a critic's input.
    afterstate: Option<Afterstate>,
    /// The critics' input columns held out of their first layer (the afterstate's raw
    /// velocities); empty without it.
    hidden_velocities: Vec<usize>,
    /// Seeds the target smoothing noise of update u as mix64(seed ^ u), so a resumed run
    /// draws what an uninterrupted one would. Drawn only when σ̃ > 0.
    target_noise_seed: u64,
    buf: Buffers,
}

#[derive(Debug, Clone, Default)]
struct Buffers {
    /// [s | a] and [s' | a'], B × (|s| + 3N).
    x: Vec<f32>,
    x_next: Vec<f32>,
    /// x with every a_j = μ_j(o_j) (`partner_actions = current`).
    x_current: Vec<f32>,
    /// [s | a with a_i = μ_i(o_i)] of the actor update.
    x_pi: Vec<f32>,
    /// Advantage learning: [s | a with a_i = μ'_i(o_i)], and Q'_i of it.
    x_target_pi: Vec<f32>,
    q_target_pi: Vec<f32>,
    a_new: Vec<f32>,
    /// T(o_i) of the batch, and Q_i with it in place of μ_i(o_i) (then the Q-filter's mask).
    a_teacher: Vec<f32>,
    q_teacher: Vec<f32>,
    obs: Vec<Vec<f32>>,
    next_obs: Vec<Vec<f32>>,
    rewards: Vec<Vec<f32>>,
    /// γ_row of each row: the discount of its bootstrap.
    discounts: Vec<f32>,
    weights: Vec<f32>,
    y: Vec<f32>,
    d_q: Vec<f32>,
    d_a: Vec<f32>,
    /// dQ/dx over a critic's whole input (with the afterstate, whose positions carry a too).
    d_x: Vec<f32>,
    /// Target actions with TD3's smoothing noise.
    a_noisy: Vec<f32>,
    td_abs: Vec<Vec<f32>>,
    grad: Vec<f32>,
    /// ∂J/∂θ of each actor network, summed over the agents acting with it.
    actor_grads: Vec<Vec<f32>>,
    actor_cache: Cache,
    critic_cache: Cache,
}

impl Maddpg {
    pub fn new(c: &Config, layout: RowLayout, rng: &mut impl Rng) -> Maddpg {
        let d = layout.dims;
        let hyper = Hyper::from_config(c);
        let actor_map = ActorMap::from_config(c);
        let afterstate = Afterstate::from_config(c);
        let critic_in =
            afterstate.map_or(d.critic_input(c.maddpg.critic_input), |af| af.input_len());
        let hidden_velocities: Vec<usize> = afterstate
            .iter()
            .flat_map(Afterstate::velocity_columns)
            .collect();
        // A critic with the afterstate never reads the raw velocities: their first-layer
        // weights start at 0 and their gradients are masked (`fit_critic`).
        let new_critic = |rng: &mut _| {
            let mut q = Mlp::with_head_init(
                critic_shape(c, critic_in),
                HeadInit::Uniform(HEAD_INIT),
                rng,
            );
            let (n_in, n_hidden) = (q.n_in(), q.layer(0).1.len());
            zero_input_columns(q.params_mut(), n_in, n_hidden, &hidden_velocities);
            TrainedNet::new(q, hyper.critic_lr)
        };
        let (mut actors, mut critics) = (Vec::new(), Vec::new());
        // Agent after agent, actor (when it is a new network) then critic: one draw order
        // from `rng` whether or not the actor is shared.
        for i in 0..d.n_uavs {
            // DDPG's head init (Lillicrap et al. 2016, §7): first actions near mid-range,
            // tanh unsaturated, first Q estimates near 0.
            if actor_map.net(i) == actors.len() {
                let actor =
                    Mlp::with_head_init(actor_shape(c, d.obs), HeadInit::Uniform(HEAD_INIT), rng);
                actors.push(TrainedNet::new(actor, hyper.actor_lr));
            }
            critics.push(new_critic(rng));
        }
        // Drawn after the networks above, so the default init does not move.
        let critics2 = if c.maddpg.twin_critics {
            (0..d.n_uavs).map(|_| new_critic(rng)).collect()
        } else {
            Vec::new()
        };
        let target_noise_seed = if hyper.target_noise > 0.0 {
            rng.next_u64()
        } else {
            0
        };
        Maddpg {
            layout,
            hyper,
            actor_map,
            actors,
            critics,
            critics2,
            updates: 0,
            teacher: ClaimTeacher::from_config(c),
            afterstate,
            hidden_velocities,
            target_noise_seed,
            buf: Buffers::default(),
        }
    }

    pub fn n_agents(&self) -> usize {
        self.critics.len()
    }

    /// The actor agent `agent` acts with.
    pub fn actor_of(&self, agent: usize) -> &TrainedNet {
        &self.actors[self.actor_map.net(agent)]
    }

    /// Sets the learning rates (the schedule's value for the current episode).
    pub fn set_learning_rates(&mut self, actor_lr: f64, critic_lr: f64) {
        for a in &mut self.actors {
            a.opt.set_lr(actor_lr as f32);
        }
        for c in self.critics.iter_mut().chain(&mut self.critics2) {
            c.opt.set_lr(critic_lr as f32);
        }
    }

    /// Parameters of every actor network, network after network (one, when shared): what the
    /// weights service carries.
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
    /// `priorities`. Refuses a batch that produced a non-finite loss, leaving the actors and
    /// the failing agent's critic (and those after it) as they were; earlier critics have
    /// stepped (the caller's [`crate::train::health`] restores them).
    pub fn update(
        &mut self,
        batch: &SampleBatch,
        priorities: &mut Vec<f64>,
    ) -> Result<UpdateStats, UpdateError> {
        let l = self.layout.clone();
        let d = l.dims;
        let n = d.n_uavs;
        let b = batch.len();
        if batch.rows.len() != b * l.len || batch.weights.len() != b {
            return Err(UpdateError::BatchShape {
                got: batch.rows.len(),
                rows: b,
                row_len: l.len,
            });
        }
        // x = [s | a], or with the afterstate [moved o | features | a].
        let ctx_w = d.critic_context(self.hyper.critic_input);
        let (xw, a_at) = match &self.afterstate {
            Some(af) => (af.input_len(), af.actions_at()),
            None => (d.critic_input(self.hyper.critic_input), ctx_w),
        };
        let (ctx, next_ctx) = match self.hyper.critic_input {
            CriticInput::GlobalState => (l.state.clone(), l.next_state.clone()),
            CriticInput::JointObservations => (l.obs.clone(), l.next_obs.clone()),
        };
        let buf = &mut self.buf;
        buf.x.resize(b * xw, 0.0);
        buf.x_next.resize(b * xw, 0.0);
        buf.obs.resize_with(n, Vec::new);
        buf.next_obs.resize_with(n, Vec::new);
        buf.rewards.resize_with(n, Vec::new);
        buf.td_abs.resize_with(n, Vec::new);
        buf.weights.clear();
        buf.weights.extend_from_slice(&batch.weights);
        buf.discounts.clear();
        for i in 0..n {
            buf.obs[i].resize(b * d.obs, 0.0);
            buf.next_obs[i].resize(b * d.obs, 0.0);
            buf.rewards[i].resize(b, 0.0);
            buf.td_abs[i].resize(b, 0.0);
        }
        // Gather the columns of the batch: x, next states and observations, rewards, γ_row.
        for (r, row) in batch.rows.chunks_exact(l.len).enumerate() {
            buf.discounts.push(row[l.discount]);
            let x = &mut buf.x[r * xw..(r + 1) * xw];
            x[..ctx_w].copy_from_slice(&row[ctx.clone()]);
            x[a_at..].copy_from_slice(&row[l.action.clone()]);
            if let Some(af) = &self.afterstate {
                af.fill(x);
            }
            let x_next = &mut buf.x_next[r * xw..(r + 1) * xw];
            x_next[..ctx_w].copy_from_slice(&row[next_ctx.clone()]);
            // o' is the afterstate of zero actions, from which put_actions moves to a'.
            x_next[a_at..].fill(0.0);
            for i in 0..n {
                buf.obs[i][r * d.obs..(r + 1) * d.obs].copy_from_slice(&row[l.agent_obs(i)]);
                buf.next_obs[i][r * d.obs..(r + 1) * d.obs]
                    .copy_from_slice(&row[l.agent_next_obs(i)]);
                buf.rewards[i][r] = row[l.reward.start + i];
            }
        }
        // 1. Target actions a'_j = μ'_j(o'_j) into x_next (TD3: + clipped noise, kept in
        //    [−1, 1]).
        let mut smoothing = (self.hyper.target_noise > 0.0)
            .then(|| StreamRng::seed_from_u64(mix64(self.target_noise_seed ^ self.updates)));
        for j in 0..n {
            let a_next = self.actors[self.actor_map.net(j)].target.forward(
                &buf.next_obs[j],
                b,
                &mut buf.actor_cache,
            );
            let a_next = match smoothing.as_mut() {
                Some(rng) => {
                    let (sigma, c) = (self.hyper.target_noise, self.hyper.target_noise_clip);
                    buf.a_noisy.clear();
                    buf.a_noisy.extend(a_next.iter().map(|a| {
                        let e: f32 = StandardNormal.sample(rng);
                        (*a + (sigma * e).clamp(-c, c)).clamp(-1.0, 1.0)
                    }));
                    &buf.a_noisy[..]
                }
                None => a_next,
            };
            put_actions(self.afterstate.as_ref(), &mut buf.x_next, a_at, j, a_next);
        }
        let actor_turn = self.updates.is_multiple_of(self.hyper.policy_delay);
        if self.hyper.partner_actions == PartnerActions::Current {
            buf.x_current.clear();
            buf.x_current.extend_from_slice(&buf.x);
            for j in 0..n {
                let a = self.actors[self.actor_map.net(j)].net.forward(
                    &buf.obs[j],
                    b,
                    &mut buf.actor_cache,
                );
                put_actions(self.afterstate.as_ref(), &mut buf.x_current, a_at, j, a);
            }
        }
        buf.actor_grads.resize_with(self.actors.len(), Vec::new);
        for (g, a) in buf.actor_grads.iter_mut().zip(&self.actors) {
            g.clear();
            g.resize(a.net.n_params(), 0.0);
        }
        let mut stats = UpdateStats::default();
        let update = self.updates;
        let af = self.afterstate.as_ref();
        for (i, critic) in self.critics.iter_mut().enumerate() {
            // 2. y_i = r_i + γ Q'_i(s', a') (twin: γ min(Q'_i¹, Q'_i²)); Q_i² learns it here.
            let q_next = critic.target.forward(&buf.x_next, b, &mut buf.critic_cache);
            buf.y.clear();
            buf.y.extend_from_slice(q_next);
            if let Some(twin) = self.critics2.get_mut(i) {
                let q2 = twin.target.forward(&buf.x_next, b, &mut buf.critic_cache);
                buf.y.iter_mut().zip(q2).for_each(|(q, q2)| *q = q.min(*q2));
            }
            for ((y, r), g) in buf.y.iter_mut().zip(&buf.rewards[i]).zip(&buf.discounts) {
                *y = r + g * *y;
            }
            // Advantage learning: y_i −= α (Q'_i(x, a_i ← μ'_i(o_i)) − Q'_i(x, a)).
            let alpha = self.hyper.advantage_learning;
            if alpha > 0.0 {
                let a_target = self.actors[self.actor_map.net(i)].target.forward(
                    &buf.obs[i],
                    b,
                    &mut buf.actor_cache,
                );
                buf.x_target_pi.clear();
                buf.x_target_pi.extend_from_slice(&buf.x);
                put_actions(af, &mut buf.x_target_pi, a_at, i, a_target);
                buf.q_target_pi.clear();
                buf.q_target_pi.extend_from_slice(critic.target.forward(
                    &buf.x_target_pi,
                    b,
                    &mut buf.critic_cache,
                ));
                let q_a = critic.target.forward(&buf.x, b, &mut buf.critic_cache);
                for ((y, v), q) in buf.y.iter_mut().zip(&buf.q_target_pi).zip(q_a) {
                    *y -= alpha * (v - q);
                }
            }
            // 3. The twin first, so that td_abs ends with Q_i's |δ|.
            let clip = self.hyper.critic_grad_clip;
            if let Some(twin) = self.critics2.get_mut(i) {
                let fit = fit_critic(
                    twin,
                    (&buf.x, &buf.y, &buf.weights),
                    clip,
                    &mut buf.critic_cache,
                    (&mut buf.d_q, &mut buf.grad, &mut buf.td_abs[i]),
                    &self.hidden_velocities,
                );
                if fit.is_none() {
                    return Err(UpdateError::NonFinite {
                        what: "twin critic loss",
                        agent: i,
                        update,
                    });
                }
            }
            let Some((loss, q_mean)) = fit_critic(
                critic,
                (&buf.x, &buf.y, &buf.weights),
                clip,
                &mut buf.critic_cache,
                (&mut buf.d_q, &mut buf.grad, &mut buf.td_abs[i]),
                &self.hidden_velocities,
            ) else {
                return Err(UpdateError::NonFinite {
                    what: "critic loss",
                    agent: i,
                    update,
                });
            };
            stats.critic_loss.push(loss);
            stats.q_mean.push(q_mean);
            if !actor_turn {
                continue;
            }

            // 4. Actor: replace a_i in x by μ_i(o_i), ascend Q_i; ∇J_i is added to the
            //    gradient of agent i's actor network, stepped after every agent (5).
            let net = self.actor_map.net(i);
            let actor = &self.actors[net].net;
            buf.a_new.clear();
            buf.a_new
                .extend_from_slice(actor.forward(&buf.obs[i], b, &mut buf.actor_cache));
            let a_cols = a_at + i * ACTION_DIM..a_at + (i + 1) * ACTION_DIM;
            buf.x_pi.clear();
            buf.x_pi
                .extend_from_slice(match self.hyper.partner_actions {
                    PartnerActions::Replay => &buf.x,
                    PartnerActions::Current => &buf.x_current,
                });
            let teacher_weight = self.hyper.teacher_weight_at(update);
            let teacher = self.teacher.filter(|_| teacher_weight > 0.0);
            if let Some(t) = teacher {
                buf.a_teacher.clear();
                for o in buf.obs[i].chunks_exact(d.obs) {
                    buf.a_teacher.extend_from_slice(&t.action(o));
                }
                put_actions(af, &mut buf.x_pi, a_at, i, &buf.a_teacher);
                buf.q_teacher.clear();
                buf.q_teacher.extend_from_slice(critic.net.forward(
                    &buf.x_pi,
                    b,
                    &mut buf.critic_cache,
                ));
            }
            put_actions(af, &mut buf.x_pi, a_at, i, &buf.a_new);
            let q_pi = critic.net.forward(&buf.x_pi, b, &mut buf.critic_cache);
            let actor_loss = -q_pi.iter().sum::<f32>() / b as f32;
            if teacher.is_some() {
                // From here on the Q-filter's mask m: 1 where T's action is rated higher.
                for (q_t, q) in buf.q_teacher.iter_mut().zip(q_pi) {
                    *q_t = f32::from(u8::from(*q_t > *q));
                }
            }
            if !actor_loss.is_finite() {
                return Err(UpdateError::NonFinite {
                    what: "actor loss",
                    agent: i,
                    update,
                });
            }
            buf.d_q.clear();
            buf.d_q.resize(b, -1.0 / b as f32);
            buf.d_a.resize(b * ACTION_DIM, 0.0);
            match af {
                None => critic.net.backward_input(
                    &mut buf.critic_cache,
                    &buf.d_q,
                    a_cols.clone(),
                    &mut buf.d_a,
                ),
                Some(af) => {
                    // dQ/da_i = ∂Q/∂a_i (the power column) + the part through the moved
                    // observation and the features.
                    buf.d_x.resize(b * xw, 0.0);
                    critic
                        .net
                        .backward_input(&mut buf.critic_cache, &buf.d_q, 0..xw, &mut buf.d_x);
                    let rows = buf.x_pi.chunks_exact(xw).zip(buf.d_x.chunks_exact(xw));
                    for ((x, g), d_a) in rows.zip(buf.d_a.chunks_exact_mut(ACTION_DIM)) {
                        d_a.copy_from_slice(&g[a_cols.clone()]);
                        af.chain(x, g, i, d_a);
                    }
                }
            }
            // + λ·(1/B)Σ‖a_i‖²: d/da = 2λa/B.
            if self.hyper.action_l2 > 0.0 {
                let k = 2.0 * self.hyper.action_l2 / b as f32;
                for (d, a) in buf.d_a.iter_mut().zip(&buf.a_new) {
                    *d += k * a;
                }
            }
            // + λ_T·(1/B)Σ m‖a_i − T‖²: d/da = 2λ_T m (a − T)/B.
            if teacher.is_some() {
                let k = 2.0 * teacher_weight / b as f32;
                for r in (0..b).filter(|&r| buf.q_teacher[r] > 0.0) {
                    let cols = r * ACTION_DIM..(r + 1) * ACTION_DIM;
                    for c in cols {
                        buf.d_a[c] += k * (buf.a_new[c] - buf.a_teacher[c]);
                    }
                }
            }
            actor.backward(
                &mut buf.actor_cache,
                &buf.d_a,
                &mut buf.actor_grads[net],
                None,
            );
            stats.actor_loss.push(actor_loss);
        }
        // 5. Each actor network steps once, on the mean gradient of the agents acting with it;
        //    then the Polyak targets. Both on every d-th update only (TD3's delay; d = 1 each).
        if actor_turn {
            let mean = 1.0 / self.actor_map.agents_per_net() as f32;
            for (actor, grad) in self.actors.iter_mut().zip(&mut buf.actor_grads) {
                grad.iter_mut().for_each(|g| *g *= mean);
                actor.step(grad, self.hyper.actor_grad_clip);
            }
            let nets = self.actors.iter_mut().chain(&mut self.critics);
            for t in nets.chain(&mut self.critics2) {
                polyak(t.target.params_mut(), t.net.params(), self.hyper.tau);
            }
        }
        // 6. Priorities.
        priorities.clear();
        for r in 0..b {
            let p = match self.hyper.priority {
                PriorityReduce::Max => buf.td_abs.iter().map(|t| t[r]).fold(0.0f32, f32::max),
                PriorityReduce::Mean => buf.td_abs.iter().map(|t| t[r]).sum::<f32>() / n as f32,
            };
            priorities.push(f64::from(p) + self.hyper.epsilon);
        }
        self.updates += 1;
        Ok(stats)
    }
}

/// Writes B actions of agent `j` (B × 3, row-major) into its columns of the B critic inputs in
/// `x`, whose actions start at column `a_at`; with the afterstate, moves agent j in each row's
/// observations from the old action's afterstate to the new one's, and rewrites the features.
fn put_actions(af: Option<&Afterstate>, x: &mut [f32], a_at: usize, j: usize, actions: &[f32]) {
    let b = actions.len() / ACTION_DIM;
    if b == 0 {
        return;
    }
    let at = a_at + j * ACTION_DIM;
    for (row, a) in x
        .chunks_exact_mut(x.len() / b)
        .zip(actions.chunks_exact(ACTION_DIM))
    {
        let (ctx, row_actions) = row.split_at_mut(a_at);
        let old = &mut row_actions[at - a_at..at - a_at + ACTION_DIM];
        match af {
            Some(af) => {
                let (ctx, features) = ctx.split_at_mut(af.context_len());
                af.act(ctx, j, old, a);
                old.copy_from_slice(a);
                af.agent_features(ctx, j, row_actions, features);
            }
            None => old.copy_from_slice(a),
        }
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use uavnes_shared::config::ConfigBuilder;
    use uavnes_shared::nn::Scratch;

    fn small(action_l2: f64, share_actor: bool) -> Config {
        ConfigBuilder::new()
            .set("users.count=10")
            .set("maddpg.gamma=0.0")
            .set("layout.rings=0")
            .set("maddpg.actor_hidden=[16]")
            .set("maddpg.critic_hidden=[32]")
            .set("maddpg.actor_lr=1e-3")
            .set(&format!("maddpg.action_l2={action_l2}"))
            .set(&format!("maddpg.share_actor={share_actor}"))
            .build()
            .unwrap()
    }

    /// `b` rows of uniform values in [−1, 1), every agent's reward `reward(row)`, each row's
    /// γ_row the one-step γ of `c`.
    fn random_batch(
        l: &RowLayout,
        c: &Config,
        rng: &mut impl Rng,
        b: usize,
        reward: impl Fn(&[f32]) -> f32,
    ) -> SampleBatch {
        let mut batch = SampleBatch::default();
        for _ in 0..b {
            let mut row: Vec<f32> = (0..l.len)
                .map(|_| rng.random::<f32>() * 2.0 - 1.0)
                .collect();
            row[l.discount] = c.maddpg.gamma as f32;
            let r = reward(&row);
            for i in 0..l.dims.n_uavs {
                row[l.reward.start + i] = r;
            }
            batch.rows.extend(row);
        }
        batch.weights = vec![1.0; b];
        batch.indices = vec![0; b];
        batch.keys = vec![0; b];
        batch.probabilities = vec![1.0 / b as f64; b];
        batch
    }

    /// Mean |μ_0(o)| after `updates` updates on rows whose reward is −‖a_0‖² (so the critic
    /// learns that small actions pay) or 0, with the given action penalty. γ = 0, so Q_0 is the
    /// reward itself and the actor can follow it as soon as the critic has learnt it.
    fn mean_abs_action(
        reward_pulls_to_zero: bool,
        action_l2: f64,
        share_actor: bool,
        updates: usize,
    ) -> f32 {
        let c = small(action_l2, share_actor);
        let l = RowLayout::from_config(&c);
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(3);
        let mut m = Maddpg::new(&c, l.clone(), &mut rng);
        // Start the actor far from zero actions: every weight ×20.
        m.actors[0]
            .net
            .params_mut()
            .iter_mut()
            .for_each(|p| *p *= 20.0);
        let b = 32;
        let mut batch = SampleBatch::default();
        let mut pr = Vec::new();
        for _ in 0..updates {
            batch = random_batch(&l, &c, &mut rng, b, |row| {
                let a0: f32 = row[l.agent_action(0)].iter().map(|x| x * x).sum();
                if reward_pulls_to_zero { -a0 } else { 0.0 }
            });
            m.update(&batch, &mut pr).unwrap();
        }
        mean_over_rows(&m, &batch, |_, a| {
            a.iter().map(|x| x.abs()).sum::<f32>() / 3.0
        })
    }

    /// The mean over `batch`'s rows of f(row, μ_0(o_0 of the row)).
    fn mean_over_rows(
        m: &Maddpg,
        batch: &SampleBatch,
        f: impl Fn(&[f32], &[f32; 3]) -> f32,
    ) -> f32 {
        let l = &m.layout;
        let mut sc = uavnes_shared::nn::Scratch::new(m.actor_of(0).net.shape());
        let mut out = [0f32; 3];
        let mut sum = 0.0;
        for r in batch.rows.chunks(l.len) {
            m.actor_of(0)
                .net
                .forward_one(&r[l.agent_obs(0)], &mut sc, &mut out);
            sum += f(r, &out);
        }
        sum / batch.len() as f32
    }

    /// Every agent's action on one o (as the actor process computes it from the published
    /// parameters), before and after 5 updates on random rows; and the number of networks.
    fn actions_on_one_observation(share_actor: bool) -> (usize, Vec<[f32; 3]>, Vec<[f32; 3]>) {
        let c = small(0.0, share_actor);
        let l = RowLayout::from_config(&c);
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(5);
        let mut m = Maddpg::new(&c, l.clone(), &mut rng);
        let o: Vec<f32> = (0..l.dims.obs)
            .map(|_| rng.random::<f32>() * 2.0 - 1.0)
            .collect();
        let act_all = |m: &Maddpg| {
            let mut p = Vec::new();
            m.actor_params(&mut p);
            let shape = actor_shape(&c, l.dims.obs);
            assert_eq!(p.len(), m.actor_map.n_params(&shape));
            let mut nets = uavnes_actor::ActorNets::from_flat(&shape, m.actor_map, &p, 1).unwrap();
            (0..l.dims.n_uavs)
                .map(|i| {
                    let mut a = [0f32; 3];
                    nets.act(i, &o, &mut a);
                    a
                })
                .collect::<Vec<_>>()
        };
        let before = act_all(&m);
        let mut pr = Vec::new();
        for _ in 0..5 {
            let batch = random_batch(&l, &c, &mut rng, 32, |row| -row[l.agent_action(1)][0]);
            m.update(&batch, &mut pr).unwrap();
        }
        (m.actors.len(), before, act_all(&m))
    }

    #[test]
    fn a_shared_actor_is_one_network_that_every_agent_acts_with() {
        let (nets, before, after) = actions_on_one_observation(true);
        let n = after.len();
        assert!(n >= 2, "needs several agents");
        assert_eq!(nets, 1);
        assert_ne!(after[0], before[0], "the updates did not move the actor");
        for i in 1..n {
            assert_eq!(before[i], before[0], "agent {i} before the updates");
            assert_eq!(after[i], after[0], "agent {i} after the updates");
        }
        // The same setup with one actor per agent gives the agents their own actions.
        let (nets, before, after) = actions_on_one_observation(false);
        assert_eq!(nets, n);
        assert!(before[1..].iter().all(|a| *a != before[0]), "{before:?}");
        assert!(after[1..].iter().all(|a| *a != after[0]), "{after:?}");
    }

    /// With the afterstate, on rows that pay −x'_0 (UAV 0's x after its move, as the critics
    /// read it) the actor learns to fly towards −x, although no critic weighs the raw velocity:
    /// the heading's worth reaches μ_0 through the moved position only.
    #[test]
    fn with_the_afterstate_the_actor_heads_where_the_moved_position_pays() {
        let mut c = small(0.0, false);
        c.maddpg.critic_afterstate = true;
        c.maddpg.twin_critics = true;
        c.maddpg.target_noise = 0.1;
        let af = Afterstate::from_config(&c).unwrap();
        let move_per_unit = c.uav.v_max_mps * c.episode.dt_s
            / uavnes_envsim::layout::Layout::new(&c.layout).half_width_m;
        let l = RowLayout::from_config(&c);
        let mut rng = StreamRng::seed_from_u64(11);
        let mut m = Maddpg::new(&c, l.clone(), &mut rng);
        let o = vec![0.1f32; l.dims.obs];
        let x_of = |m: &Maddpg| {
            let net = &m.actors[0].net;
            let mut a = [0f32; 3];
            net.forward_one(&o, &mut Scratch::new(net.shape()), &mut a);
            a[0]
        };
        let before = x_of(&m);
        let mut priorities = Vec::new();
        for _ in 0..1500 {
            let batch = random_batch(&l, &c, &mut rng, 64, |row| {
                let x = row[l.agent_obs(0).start];
                let a_x = row[l.action.start];
                -(x + a_x * move_per_unit as f32) * 10.0
            });
            m.update(&batch, &mut priorities).unwrap();
        }
        let after = x_of(&m);
        assert!(
            after < -0.5 && after < before - 0.5,
            "a_x {before} → {after}"
        );
        // No critic, twin or target reads the raw velocities.
        let columns: Vec<usize> = af.velocity_columns().collect();
        for q in m.critics.iter().chain(&m.critics2) {
            for net in [&q.net, &q.target] {
                let (w, _) = net.layer(0);
                for row in w.chunks_exact(net.n_in()) {
                    assert!(columns.iter().all(|&c| row[c] == 0.0));
                }
            }
        }
    }

    /// put_actions moves agent j from its old action's afterstate to the new one's: the row it
    /// leaves is the row built from scratch for the new joint action, features included.
    #[test]
    fn putting_an_action_gives_the_afterstate_row_of_the_new_joint_action() {
        let mut c = small(0.0, false);
        c.maddpg.critic_afterstate = true;
        let af = Afterstate::from_config(&c).unwrap();
        let d = RowLayout::from_config(&c).dims;
        let mut rng = StreamRng::seed_from_u64(3);
        let mut uniform = |len: usize| -> Vec<f32> {
            (0..len).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect()
        };
        let n = d.n_uavs;
        for _ in 0..20 {
            let obs = uniform(n * d.obs);
            let old = uniform(n * ACTION_DIM);
            let j = 1;
            let new_j = uniform(ACTION_DIM);
            let mut moved = Vec::new();
            af.critic_row(&obs, &old, &mut moved);
            put_actions(Some(&af), &mut moved, af.actions_at(), j, &new_j);
            let mut new = old.clone();
            new[j * ACTION_DIM..(j + 1) * ACTION_DIM].copy_from_slice(&new_j);
            let mut scratch = Vec::new();
            af.critic_row(&obs, &new, &mut scratch);
            assert_eq!(moved.len(), scratch.len());
            for (k, (x, y)) in moved.iter().zip(&scratch).enumerate() {
                assert!(
                    (x - y).abs() < 1e-5,
                    "column {k}: put {x}, from scratch {y}"
                );
            }
        }
    }

    #[test]
    fn actor_follows_the_critic_towards_better_actions() {
        for share in [false, true] {
            let before = mean_abs_action(true, 0.0, share, 1);
            let after = mean_abs_action(true, 0.0, share, 3000);
            assert!(
                after < 0.5 * before,
                "share_actor {share}: mean |a| {before} → {after}"
            );
        }
    }

    /// Agent 0's actor after one update on `batch`, with the critics frozen (a learning rate
    /// far below f32 resolution), so only the actor step's inputs can differ.
    fn actor_0_after_update(partner_actions: &str, batch: &SampleBatch) -> Vec<f32> {
        let c = ConfigBuilder::new()
            .set("users.count=10")
            .set("layout.rings=0")
            .set("maddpg.actor_hidden=[16]")
            .set("maddpg.critic_hidden=[32]")
            .set("maddpg.critic_lr=1e-30")
            .set(&format!("maddpg.partner_actions=\"{partner_actions}\""))
            .build()
            .unwrap();
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(5);
        let mut m = Maddpg::new(&c, RowLayout::from_config(&c), &mut rng);
        let critics: Vec<Vec<f32>> = m.critics.iter().map(|q| q.net.params().to_vec()).collect();
        m.update(batch, &mut Vec::new()).unwrap();
        for (q, before) in m.critics.iter().zip(&critics) {
            assert!(
                max_diff(q.net.params(), before) < 1e-20,
                "the critics must stay frozen"
            );
        }
        m.actor_of(0).net.params().to_vec()
    }

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    #[test]
    fn partner_actions_come_from_the_replay_or_from_the_current_policies() {
        let c = small(0.0, false);
        let l = RowLayout::from_config(&c);
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(4);
        let a = random_batch(&l, &c, &mut rng, 32, |_| 0.5);
        // The same rows with other replayed actions of agent 1.
        let mut b = a.clone();
        for row in b.rows.chunks_mut(l.len) {
            for v in &mut row[l.agent_action(1)] {
                *v = -*v * 0.5 + 0.25;
            }
        }
        let (ra, rb) = (
            actor_0_after_update("replay", &a),
            actor_0_after_update("replay", &b),
        );
        // One Adam step moves each parameter by about actor_lr = 1e-4.
        let replayed = max_diff(&ra, &rb);
        assert!(
            replayed > 1e-5,
            "with replayed partner actions, the batch's a_1 enters J_0: {replayed}"
        );
        let (ca, cb) = (
            actor_0_after_update("current", &a),
            actor_0_after_update("current", &b),
        );
        let current = max_diff(&ca, &cb);
        assert!(
            current < 1e-7,
            "with current partner actions, the batch's a_1 must not matter: {current}"
        );
        assert!(
            max_diff(&ca, &ra) > 1e-5,
            "current and replayed partner actions step differently"
        );
    }

    #[test]
    fn action_penalty_pulls_actions_to_zero_without_reward() {
        let without = mean_abs_action(false, 0.0, false, 1000);
        let with = mean_abs_action(false, 1.0, false, 1000);
        assert!(
            with < 0.5 * without,
            "mean |a| without penalty {without}, with {with}"
        );
    }

    fn teacher_config(teacher_weight: f64, critic_lr: f64) -> Config {
        ConfigBuilder::new()
            .set("users.count=10")
            .set("layout.rings=0")
            .set("maddpg.gamma=0.0")
            .set("maddpg.actor_hidden=[32]")
            .set("maddpg.critic_hidden=[32]")
            .set("maddpg.actor_lr=1e-3")
            .set(&format!("maddpg.critic_lr={critic_lr}"))
            .set("observation.claim=true")
            .set("observation.offset_scale_m=50")
            .set(&format!("maddpg.teacher_weight={teacher_weight}"))
            .build()
            .unwrap()
    }

    /// Actor 0 after one update on `batch` with a frozen critic, with and without the teacher;
    /// `blind`: critic 0's first-layer weights of a_0 are zero, so Q_0 cannot tell T from μ_0.
    fn actor_0_with_and_without_teacher(blind: bool, batch: &SampleBatch) -> (Vec<f32>, Vec<f32>) {
        let c = teacher_config(1.0, 1e-30);
        let l = RowLayout::from_config(&c);
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(8);
        let mut with = Maddpg::new(&c, l.clone(), &mut rng);
        if blind {
            let n_in = with.critics[0].net.n_in();
            let a0 = l.dims.critic_context(with.hyper.critic_input);
            let hidden = with.critics[0].net.layer(0).1.len();
            let w = with.critics[0].net.params_mut();
            for o in 0..hidden {
                w[o * n_in + a0..o * n_in + a0 + ACTION_DIM].fill(0.0);
            }
        }
        let mut without = with.clone();
        without.hyper.teacher_weight = 0.0;
        with.update(batch, &mut Vec::new()).unwrap();
        without.update(batch, &mut Vec::new()).unwrap();
        (
            with.actor_of(0).net.params().to_vec(),
            without.actor_of(0).net.params().to_vec(),
        )
    }

    #[test]
    fn the_teacher_pulls_only_where_the_critic_rates_it_higher() {
        let c = teacher_config(1.0, 1e-30);
        let l = RowLayout::from_config(&c);
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(6);
        let batch = random_batch(&l, &c, &mut rng, 64, |_| 0.1);
        let (with, without) = actor_0_with_and_without_teacher(true, &batch);
        assert_eq!(
            max_diff(&with, &without),
            0.0,
            "Q_0 rates T and μ_0 alike: the filter must let no row through"
        );
        let (with, without) = actor_0_with_and_without_teacher(false, &batch);
        assert!(
            max_diff(&with, &without) > 1e-5,
            "a critic that sees a_0 rates T higher on some rows"
        );
    }

    /// Mean ‖μ_0(o) − T(o)‖ over fresh rows after `updates` updates on rows that pay
    /// −‖a_0 − T(o_0)‖², so the critic rates T best and the filter lets the teacher pull.
    fn distance_to_teacher(teacher_weight: f64, updates: usize) -> f32 {
        let c = teacher_config(teacher_weight, 1e-3);
        let l = RowLayout::from_config(&c);
        let teacher = ClaimTeacher::from_config(&c).unwrap();
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(3);
        let mut m = Maddpg::new(&c, l.clone(), &mut rng);
        let gap = |row: &[f32], a: &[f32]| {
            let t = teacher.action(&row[l.agent_obs(0)]);
            a.iter().zip(t).map(|(x, y)| (x - y).powi(2)).sum::<f32>()
        };
        let mut pr = Vec::new();
        for _ in 0..updates {
            let batch = random_batch(&l, &c, &mut rng, 32, |row| {
                -gap(row, &row[l.agent_action(0)])
            });
            m.update(&batch, &mut pr).unwrap();
        }
        let test = random_batch(&l, &c, &mut rng, 256, |_| 0.0);
        mean_over_rows(&m, &test, |r, a| gap(r, a).sqrt())
    }

    #[test]
    fn the_teacher_pulls_the_actor_towards_its_actions() {
        let start = distance_to_teacher(0.0, 1);
        let alone = distance_to_teacher(0.0, 1500);
        let taught = distance_to_teacher(5.0, 1500);
        assert!(
            taught < 0.8 * alone && taught < 0.6 * start,
            "‖μ_0 − T‖: at the start {start}, after 1500 updates by the critic alone {alone}, with the teacher {taught}"
        );
    }

    fn td3_config(sets: &[&str]) -> Config {
        let mut b = ConfigBuilder::new()
            .set("users.count=10")
            .set("layout.rings=0")
            .set("maddpg.actor_hidden=[16]")
            .set("maddpg.critic_hidden=[32]");
        for s in sets {
            b = b.set(s);
        }
        b.build().unwrap()
    }

    /// The TD3 tests' rows: 32 random rows of the default-sized config paying 0.3.
    fn td3_batch() -> (RowLayout, SampleBatch) {
        let c = td3_config(&[]);
        let l = RowLayout::from_config(&c);
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(4);
        let batch = random_batch(&l, &c, &mut rng, 32, |_| 0.3);
        (l, batch)
    }

    #[test]
    fn with_a_policy_delay_the_actors_and_targets_step_on_every_dth_update() {
        let c = td3_config(&["maddpg.policy_delay=2"]);
        let l = RowLayout::from_config(&c);
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(2);
        let mut m = Maddpg::new(&c, l.clone(), &mut rng);
        let snapshot = |m: &Maddpg| {
            (
                m.actors[0].net.params().to_vec(),
                m.actors[0].target.params().to_vec(),
                m.critics[0].net.params().to_vec(),
                m.critics[0].target.params().to_vec(),
            )
        };
        for update in 0..4 {
            let batch = random_batch(&l, &c, &mut rng, 32, |row| row[0]);
            let before = snapshot(&m);
            let stats = m.update(&batch, &mut Vec::new()).unwrap();
            let after = snapshot(&m);
            let moved = |a: &[f32], b: &[f32]| max_diff(a, b) > 0.0;
            assert!(
                moved(&before.2, &after.2),
                "update {update}: the critic steps"
            );
            let turn = update % 2 == 0;
            assert_eq!(moved(&before.0, &after.0), turn, "update {update}: actor");
            assert_eq!(
                moved(&before.1, &after.1),
                turn,
                "update {update}: actor target"
            );
            assert_eq!(
                moved(&before.3, &after.3),
                turn,
                "update {update}: critic target"
            );
            assert_eq!(stats.actor_loss.is_empty(), !turn);
        }
    }

    /// Critic 0 after one update on `batch` with these settings, from the same initial nets.
    fn critic_0_after_update(sets: &[&str], batch: &SampleBatch) -> Vec<f32> {
        let c = td3_config(sets);
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(7);
        let mut m = Maddpg::new(&c, RowLayout::from_config(&c), &mut rng);
        m.update(batch, &mut Vec::new()).unwrap();
        m.critics[0].net.params().to_vec()
    }

    /// `critic_layer_norm` normalises the critics' hidden layers only: the actors (what the wire
    /// carries) and every parameter count stay as they were, and the same initial parameters
    /// take another step.
    #[test]
    fn layer_norm_reaches_the_critics_and_nothing_else() {
        let c = td3_config(&["maddpg.critic_layer_norm=true"]);
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(7);
        let m = Maddpg::new(&c, RowLayout::from_config(&c), &mut rng);
        let plain_c = td3_config(&[]);
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(7);
        let plain = Maddpg::new(&plain_c, RowLayout::from_config(&plain_c), &mut rng);
        for (a, b) in m.critics.iter().zip(&plain.critics) {
            assert_eq!(a.net.shape().norm, Norm::Layer);
            assert_eq!(a.target.shape().norm, Norm::Layer);
            assert_eq!(a.net.params(), b.net.params(), "the same draws");
        }
        for a in &m.actors {
            assert_eq!(a.net.shape().norm, Norm::None);
        }
        let (_, batch) = td3_batch();
        let normed = critic_0_after_update(&["maddpg.critic_layer_norm=true"], &batch);
        let unnormed = critic_0_after_update(&[], &batch);
        assert!(normed.iter().all(|x| x.is_finite()));
        assert!(
            max_diff(&normed, &unnormed) > 0.0,
            "layer norm changes the step"
        );
    }

    /// y_i = r_i + γ_row Q'_i: each row brings its own discount (a window of the n-step
    /// rollout cut short by the episode's end spans fewer decisions); the config's γ is the
    /// actors' business, not the update's.
    #[test]
    fn the_target_bootstraps_with_each_rows_own_discount() {
        let (l, batch) = td3_batch();
        let plain = critic_0_after_update(&[], &batch);
        let other_gamma = critic_0_after_update(&["maddpg.gamma=0.5", "maddpg.n_step=3"], &batch);
        assert_eq!(
            max_diff(&plain, &other_gamma),
            0.0,
            "the update reads γ_row only"
        );
        let mut cut = batch.clone();
        for row in cut.rows.chunks_exact_mut(l.len).step_by(2) {
            row[l.discount] = 0.5;
        }
        assert!(
            max_diff(&plain, &critic_0_after_update(&[], &cut)) > 0.0,
            "γ_row = 0.5 on half the rows changes y_i"
        );
    }

    #[test]
    fn target_smoothing_noise_moves_the_td_target_within_its_clip() {
        let (_, batch) = td3_batch();
        let plain = critic_0_after_update(&[], &batch);
        let noisy = critic_0_after_update(&["maddpg.target_noise=0.2"], &batch);
        let clipped = critic_0_after_update(
            &["maddpg.target_noise=0.2", "maddpg.target_noise_clip=0.0"],
            &batch,
        );
        assert!(max_diff(&plain, &noisy) > 0.0, "σ̃ = 0.2 changes y_i");
        assert_eq!(
            max_diff(&plain, &clipped),
            0.0,
            "a clip of 0 leaves no noise"
        );
        // Deterministic: the same update draws the same noise.
        assert_eq!(
            noisy,
            critic_0_after_update(&["maddpg.target_noise=0.2"], &batch)
        );
    }

    /// With twin critics, y_i takes the lower of the two target critics. With Q_i²'s target
    /// head raised far above Q_i¹'s, critic 1 steps exactly as without a twin (the twin is
    /// drawn after every other network, so critic 1 starts the same); lowered, it steps on Q'².
    #[test]
    fn twin_critics_learn_the_lower_target() {
        let (l, batch) = td3_batch();
        let after = |twin_shift: Option<f32>| {
            let c = td3_config(&[&format!("maddpg.twin_critics={}", twin_shift.is_some())]);
            let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(7);
            let mut m = Maddpg::new(&c, l.clone(), &mut rng);
            if let Some(shift) = twin_shift {
                assert_eq!(m.critics2.len(), m.critics.len());
                let bias = m.critics2[0].target.params().len() - 1;
                m.critics2[0].target.params_mut()[bias] += shift;
            }
            m.update(&batch, &mut Vec::new()).unwrap();
            m.critics[0].net.params().to_vec()
        };
        let single = after(None);
        assert_eq!(
            max_diff(&single, &after(Some(100.0))),
            0.0,
            "Q'² far above Q'¹: y is Q'¹'s"
        );
        assert!(
            max_diff(&single, &after(Some(-100.0))) > 1e-4,
            "Q'² far below: y is Q'²'s"
        );
    }

    /// Advantage learning subtracts α (Q'_0(x, a_0 ← μ'_0(o_0)) − Q'_0(x, a)) from y_0. Where
    /// that gap is 0 (a target critic blind to a_0, or a batch whose a_0 is μ'_0(o_0)), critic 0
    /// steps exactly as without it; elsewhere it steps differently.
    #[test]
    fn advantage_learning_moves_the_target_by_the_target_critics_action_gap() {
        let (l, batch) = td3_batch();
        let fresh = |alpha: f64| {
            let c = td3_config(&[&format!("maddpg.advantage_learning={alpha}")]);
            let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(7);
            Maddpg::new(&c, l.clone(), &mut rng)
        };
        let critic_0_after = |alpha: f64, blind: bool, batch: &SampleBatch| {
            let mut m = fresh(alpha);
            if blind {
                let target = &mut m.critics[0].target;
                let n_in = target.n_in();
                let a0 = l.dims.critic_context(m.hyper.critic_input);
                let hidden = target.layer(0).1.len();
                let w = target.params_mut();
                for o in 0..hidden {
                    w[o * n_in + a0..o * n_in + a0 + ACTION_DIM].fill(0.0);
                }
            }
            m.update(batch, &mut Vec::new()).unwrap();
            m.critics[0].net.params().to_vec()
        };
        assert!(
            max_diff(
                &critic_0_after(0.0, false, &batch),
                &critic_0_after(0.5, false, &batch)
            ) > 1e-6,
            "α = 0.5 moves y_0"
        );
        assert_eq!(
            max_diff(
                &critic_0_after(0.0, true, &batch),
                &critic_0_after(0.5, true, &batch)
            ),
            0.0,
            "Q'_0 blind to a_0: no gap"
        );
        // The batch's a_0 made μ'_0(o_0): no gap either.
        let m = fresh(0.5);
        let mut on_policy = batch.clone();
        let mut cache = Cache::default();
        for row in on_policy.rows.chunks_exact_mut(l.len) {
            let o0 = row[l.agent_obs(0)].to_vec();
            let a = m.actor_of(0).target.forward(&o0, 1, &mut cache).to_vec();
            row[l.agent_action(0)].copy_from_slice(&a);
        }
        let d = max_diff(
            &critic_0_after(0.0, false, &on_policy),
            &critic_0_after(0.5, false, &on_policy),
        );
        assert!(d < 1e-6, "a_0 = μ'_0(o_0): the critics differ by {d}");
    }
}
