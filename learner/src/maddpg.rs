//! MADDPG with centralised critics and decentralised actors (Lowe et al. 2017; the paper's
//! sec. IV), readable top to bottom, in the style of CleanRL.
//!
//! For each UAV i: an actor μ_i(o_i) → a_i ∈ [−1, 1]³ (tanh head) that sees only its own
//! observation, and a critic Q_i(s, a_1, …, a_N) that sees the global state (or, as a setting, the
//! joint observations o_1..o_N) and every action.
//! One update, on a batch B drawn from the joint prioritized replay:
//!
//! 1. a'_j = μ'_j(o'_j) for every j (target actors);
//! 2. y_i = r_i + γ·Q'_i(s', a'_1, …, a'_N) (target critics). Episodes end only by the time
//!    limit T, a truncation: the target bootstraps through it (the state carries no clock);
//! 3. critic loss L_i = (1/B) Σ_b w_b (Q_i(s, a) − y_i)², w the PER importance weights;
//! 4. actor loss J_i = −(1/B) Σ_b Q_i(s, a_1, …, μ_i(o_i), …, a_N) (+ λ·(1/B)Σ_b ‖μ_i(o_i)‖²
//!    when `action_l2` > 0), the other agents' actions from the batch, through the just-updated
//!    critic;
//! 5. gradients clipped to a norm, Adam steps, Polyak targets θ' ← τθ + (1 − τ)θ';
//! 6. new priority of each row: max_i |δ_i| + ε (or the mean over i, a setting).

use crate::optim::{Adam, clip_grad_norm};
use crate::replay::SampleBatch;
use rand::Rng;
use uavnes_shared::config::{Config, CriticInput, PriorityReduce};
use uavnes_shared::dims::ACTION_DIM;
use uavnes_shared::nn::{Cache, Head, HeadInit, Mlp, MlpShape, polyak};

/// Bound of the uniform init of both heads.
const HEAD_INIT: f32 = 3e-3;
use uavnes_shared::transition::RowLayout;

/// The hyperparameters of the update, each named once (config `[maddpg]`).
#[derive(Debug, Clone, PartialEq)]
pub struct Hyper {
    pub critic_input: CriticInput,
    /// γ, discount.
    pub gamma: f32,
    /// τ, Polyak rate.
    pub tau: f32,
    pub actor_lr: f64,
    pub critic_lr: f64,
    pub actor_grad_clip: f32,
    pub critic_grad_clip: f32,
    /// λ of the λ·mean‖a_i‖² actor penalty.
    pub action_l2: f32,
    pub priority: PriorityReduce,
    /// ε of the priority |δ| + ε.
    pub epsilon: f64,
}

impl Hyper {
    pub fn from_config(c: &Config) -> Hyper {
        let m = &c.maddpg;
        Hyper {
            critic_input: m.critic_input,
            gamma: m.gamma as f32,
            tau: m.tau as f32,
            actor_lr: m.actor_lr,
            critic_lr: m.critic_lr,
            actor_grad_clip: m.actor_grad_clip as f32,
            critic_grad_clip: m.critic_grad_clip as f32,
            action_l2: m.action_l2 as f32,
            priority: m.priority,
            epsilon: c.replay.epsilon,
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
    }
}

pub fn critic_shape(c: &Config, critic_input: usize) -> MlpShape {
    let mut sizes = vec![critic_input];
    sizes.extend(c.maddpg.critic_hidden.iter().map(|&h| h as usize));
    sizes.push(1);
    MlpShape {
        sizes,
        head: Head::Linear,
    }
}

/// One UAV's networks and optimisers.
#[derive(Debug, Clone)]
pub struct Agent {
    pub actor: Mlp,
    pub actor_target: Mlp,
    pub critic: Mlp,
    pub critic_target: Mlp,
    pub actor_opt: Adam,
    pub critic_opt: Adam,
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
    pub agents: Vec<Agent>,
    pub updates: u64,
    buf: Buffers,
}

#[derive(Debug, Clone, Default)]
struct Buffers {
    /// [s | a] and [s' | a'], B × (|s| + 3N).
    x: Vec<f32>,
    x_next: Vec<f32>,
    /// [s | a with a_i = μ_i(o_i)] of the actor update.
    x_pi: Vec<f32>,
    a_new: Vec<f32>,
    obs: Vec<Vec<f32>>,
    next_obs: Vec<Vec<f32>>,
    rewards: Vec<Vec<f32>>,
    weights: Vec<f32>,
    y: Vec<f32>,
    d_q: Vec<f32>,
    d_a: Vec<f32>,
    td_abs: Vec<Vec<f32>>,
    grad: Vec<f32>,
    actor_cache: Cache,
    critic_cache: Cache,
}

impl Maddpg {
    pub fn new(c: &Config, layout: RowLayout, rng: &mut impl Rng) -> Maddpg {
        let d = layout.dims;
        let hyper = Hyper::from_config(c);
        let agents = (0..d.n_uavs)
            .map(|_| {
                // DDPG's head init (Lillicrap et al. 2016, §7): first actions near mid-range,
                // tanh unsaturated, first Q estimates near 0.
                let actor =
                    Mlp::with_head_init(actor_shape(c, d.obs), HeadInit::Uniform(HEAD_INIT), rng);
                let critic = Mlp::with_head_init(
                    critic_shape(c, d.critic_input(c.maddpg.critic_input)),
                    HeadInit::Uniform(HEAD_INIT),
                    rng,
                );
                Agent {
                    actor_opt: Adam::new(actor.n_params(), hyper.actor_lr as f32),
                    critic_opt: Adam::new(critic.n_params(), hyper.critic_lr as f32),
                    actor_target: actor.clone(),
                    critic_target: critic.clone(),
                    actor,
                    critic,
                }
            })
            .collect();
        Maddpg {
            layout,
            hyper,
            agents,
            updates: 0,
            buf: Buffers::default(),
        }
    }

    pub fn n_agents(&self) -> usize {
        self.agents.len()
    }

    /// Sets the learning rates (the schedule's value for the current episode).
    pub fn set_learning_rates(&mut self, actor_lr: f64, critic_lr: f64) {
        for a in &mut self.agents {
            a.actor_opt.set_lr(actor_lr as f32);
            a.critic_opt.set_lr(critic_lr as f32);
        }
    }

    /// Parameters of every actor, agent after agent: what the weights service carries.
    pub fn actor_params(&self, out: &mut Vec<f32>) {
        out.clear();
        for a in &self.agents {
            out.extend_from_slice(a.actor.params());
        }
    }

    pub fn actor_params_len(&self) -> usize {
        self.agents.iter().map(|a| a.actor.n_params()).sum()
    }

    /// One MADDPG update on `batch`; writes each row's new priority (|δ| + ε, before α) into
    /// `priorities`. Refuses a batch that produced a non-finite loss, leaving every network
    /// and optimiser as it was before the failing agent's step.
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
        let xw = d.critic_input(self.hyper.critic_input);
        let a_at = d.critic_context(self.hyper.critic_input);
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
        for i in 0..n {
            buf.obs[i].resize(b * d.obs, 0.0);
            buf.next_obs[i].resize(b * d.obs, 0.0);
            buf.rewards[i].resize(b, 0.0);
            buf.td_abs[i].resize(b, 0.0);
        }
        // Gather the columns of the batch: x = [s | a], next states and observations, rewards.
        for (r, row) in batch.rows.chunks_exact(l.len).enumerate() {
            let x = &mut buf.x[r * xw..(r + 1) * xw];
            x[..a_at].copy_from_slice(&row[ctx.clone()]);
            x[a_at..].copy_from_slice(&row[l.action.clone()]);
            buf.x_next[r * xw..r * xw + a_at].copy_from_slice(&row[next_ctx.clone()]);
            for i in 0..n {
                buf.obs[i][r * d.obs..(r + 1) * d.obs].copy_from_slice(&row[l.agent_obs(i)]);
                buf.next_obs[i][r * d.obs..(r + 1) * d.obs]
                    .copy_from_slice(&row[l.agent_next_obs(i)]);
                buf.rewards[i][r] = row[l.reward.start + i];
            }
        }
        // 1. Target actions a'_j = μ'_j(o'_j) into x_next.
        for (j, agent) in self.agents.iter().enumerate() {
            let a_next = agent
                .actor_target
                .forward(&buf.next_obs[j], b, &mut buf.actor_cache);
            for r in 0..b {
                let at = r * xw + a_at + j * ACTION_DIM;
                buf.x_next[at..at + ACTION_DIM]
                    .copy_from_slice(&a_next[r * ACTION_DIM..(r + 1) * ACTION_DIM]);
            }
        }
        let mut stats = UpdateStats::default();
        let update = self.updates;
        for (i, agent) in self.agents.iter_mut().enumerate() {
            // 2. y_i = r_i + γ Q'_i(s', a').
            let q_next = agent
                .critic_target
                .forward(&buf.x_next, b, &mut buf.critic_cache);
            buf.y.clear();
            buf.y.extend(
                buf.rewards[i]
                    .iter()
                    .zip(q_next)
                    .map(|(r, q)| r + self.hyper.gamma * q),
            );
            // 3. Weighted squared TD error; dL/dQ = 2 w δ / B.
            let q = agent.critic.forward(&buf.x, b, &mut buf.critic_cache);
            buf.d_q.clear();
            let mut loss = 0.0f32;
            let mut q_sum = 0.0f32;
            for r in 0..b {
                let delta = q[r] - buf.y[r];
                buf.td_abs[i][r] = delta.abs();
                loss += buf.weights[r] * delta * delta / b as f32;
                q_sum += q[r];
                buf.d_q.push(2.0 * buf.weights[r] * delta / b as f32);
            }
            if !loss.is_finite() {
                return Err(UpdateError::NonFinite {
                    what: "critic loss",
                    agent: i,
                    update,
                });
            }
            descend(
                &mut agent.critic,
                &mut agent.critic_opt,
                &mut buf.critic_cache,
                &buf.d_q,
                &mut buf.grad,
                self.hyper.critic_grad_clip,
            );
            stats.critic_loss.push(loss);
            stats.q_mean.push(q_sum / b as f32);

            // 4. Actor: replace a_i in x by μ_i(o_i), ascend Q_i.
            buf.a_new.clear();
            buf.a_new
                .extend_from_slice(agent.actor.forward(&buf.obs[i], b, &mut buf.actor_cache));
            let a_cols = a_at + i * ACTION_DIM..a_at + (i + 1) * ACTION_DIM;
            buf.x_pi.clear();
            buf.x_pi.extend_from_slice(&buf.x);
            for r in 0..b {
                let at = r * xw + a_cols.start;
                buf.x_pi[at..at + ACTION_DIM]
                    .copy_from_slice(&buf.a_new[r * ACTION_DIM..(r + 1) * ACTION_DIM]);
            }
            let q_pi = agent.critic.forward(&buf.x_pi, b, &mut buf.critic_cache);
            let actor_loss = -q_pi.iter().sum::<f32>() / b as f32;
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
            agent
                .critic
                .backward_input(&mut buf.critic_cache, &buf.d_q, a_cols, &mut buf.d_a);
            // + λ·(1/B)Σ‖a_i‖²: d/da = 2λa/B.
            if self.hyper.action_l2 > 0.0 {
                let k = 2.0 * self.hyper.action_l2 / b as f32;
                for (d, a) in buf.d_a.iter_mut().zip(&buf.a_new) {
                    *d += k * a;
                }
            }
            descend(
                &mut agent.actor,
                &mut agent.actor_opt,
                &mut buf.actor_cache,
                &buf.d_a,
                &mut buf.grad,
                self.hyper.actor_grad_clip,
            );
            stats.actor_loss.push(actor_loss);
        }
        // 5. Polyak targets.
        for agent in &mut self.agents {
            polyak(
                agent.actor_target.params_mut(),
                agent.actor.params(),
                self.hyper.tau,
            );
            polyak(
                agent.critic_target.params_mut(),
                agent.critic.params(),
                self.hyper.tau,
            );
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

/// One optimiser step of `net` on dL/dy = `d_out` through the forward held in `cache`:
/// backward, clip the gradient norm, Adam.
fn descend(
    net: &mut Mlp,
    opt: &mut Adam,
    cache: &mut Cache,
    d_out: &[f32],
    grad: &mut Vec<f32>,
    clip: f32,
) {
    grad.clear();
    grad.resize(net.n_params(), 0.0);
    net.backward(cache, d_out, grad, None);
    clip_grad_norm(grad, clip);
    opt.step(net.params_mut(), grad);
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use uavnes_shared::config::ConfigBuilder;

    /// Mean |μ_0(o)| after `updates` updates on rows whose reward is −‖a_0‖² (so the critic
    /// learns that small actions pay) or 0, with the given action penalty. γ = 0, so Q_0 is the
    /// reward itself and the actor can follow it as soon as the critic has learnt it.
    fn mean_abs_action(reward_pulls_to_zero: bool, action_l2: f64, updates: usize) -> f32 {
        let c = ConfigBuilder::new()
            .set("users.count=10")
            .set("maddpg.gamma=0.0")
            .set("layout.rings=0")
            .set("maddpg.actor_hidden=[16]")
            .set("maddpg.critic_hidden=[32]")
            .set("maddpg.actor_lr=1e-3")
            .set(&format!("maddpg.action_l2={action_l2}"))
            .build()
            .unwrap();
        let l = RowLayout::from_config(&c);
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(3);
        let mut m = Maddpg::new(&c, l.clone(), &mut rng);
        // Start the actor far from zero actions: every weight ×20.
        m.agents[0]
            .actor
            .params_mut()
            .iter_mut()
            .for_each(|p| *p *= 20.0);
        let b = 32;
        let mut batch = SampleBatch::default();
        let mut pr = Vec::new();
        for _ in 0..updates {
            batch.rows.clear();
            for _ in 0..b {
                let mut row: Vec<f32> = (0..l.len)
                    .map(|_| rng.random::<f32>() * 2.0 - 1.0)
                    .collect();
                let a0: f32 = row[l.agent_action(0)].iter().map(|x| x * x).sum();
                for i in 0..l.dims.n_uavs {
                    row[l.reward.start + i] = if reward_pulls_to_zero { -a0 } else { 0.0 };
                }
                batch.rows.extend(row);
            }
            batch.weights = vec![1.0; b];
            batch.indices = vec![0; b];
            batch.keys = vec![0; b];
            batch.probabilities = vec![1.0 / b as f64; b];
            m.update(&batch, &mut pr).unwrap();
        }
        let mut sc = uavnes_shared::nn::Scratch::new(m.agents[0].actor.shape());
        let mut out = [0f32; 3];
        let mut sum = 0.0;
        for r in batch.rows.chunks(l.len) {
            m.agents[0]
                .actor
                .forward_one(&r[l.agent_obs(0)], &mut sc, &mut out);
            sum += out.iter().map(|x| x.abs()).sum::<f32>() / 3.0;
        }
        sum / b as f32
    }

    #[test]
    fn actor_follows_the_critic_towards_better_actions() {
        let before = mean_abs_action(true, 0.0, 1);
        let after = mean_abs_action(true, 0.0, 3000);
        assert!(after < 0.5 * before, "mean |a| {before} → {after}");
    }

    #[test]
    fn action_penalty_pulls_actions_to_zero_without_reward() {
        let without = mean_abs_action(false, 0.0, 1000);
        let with = mean_abs_action(false, 1.0, 1000);
        assert!(
            with < 0.5 * without,
            "mean |a| without penalty {without}, with {with}"
        );
    }
}
