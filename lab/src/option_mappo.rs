//! The on-policy comparison for target choices: MAPPO (Yu et al. 2022) with one shared actor
//! over [`crate::option_dqn`]'s targets and controller and a centralised value
//! (`lab.algo = "option_mappo"`; docs/experiments.md §9).
//!
//! The actor π(a | o_i) is a softmax over the open choices of the paper's o_i (eq. 24); each UAV
//! draws from it when its decision ends (a flight on arrival or after `max_option_steps`, a stay
//! after `stay_steps`), so a transit is one decision. The value V(s, o_i) reads the global state
//! and the UAV's own o_i (MAPPO's agent-specific global state). A decision of τ steps earns its
//! discounted eq.-27 reward R = Σ_{j<τ} γ^j r_i(t + j), as in the independent learner; its
//! advantage is GAE over the UAV's decisions with γ^τ in place of γ:
//! δ = R + γ^τ V(s', o'_i) − V(s, o_i), A = δ + γ^τ λ A'. The time limit truncates, so an
//! episode's last decisions bootstrap from V at its end. Each iteration plays one episode in
//! each of `lab.option_dqn.envs` environments, then takes `epochs` passes of `minibatches`
//! PPO-clip steps on the actor (with an entropy bonus) and on the value (squared error).

use crate::config::{LabConfig, OptionMappoConfig};
use crate::option_dqn::{Draw, OptionPolicy, Targets, Trained, softmax_where};
use rand::seq::SliceRandom;
use std::io;
use std::ops::Range;
use std::path::Path;
use std::time::Instant;
use uavnes_actor::rollout::train_episode_seed;
use uavnes_envsim::evaluation::EpisodeAccumulator;
use uavnes_envsim::observation::CellStates;
use uavnes_envsim::{Action, Env, EnvSpec, Policy};
use uavnes_learner::maddpg::UpdateStats;
use uavnes_learner::optim::{Adam, clip_grad_norm};
use uavnes_learner::train::metrics::{MetricsWriter, Totals};
use uavnes_shared::Config;
use uavnes_shared::nn::{Cache, Head, Mlp, MlpShape};
use uavnes_shared::streams::{Stream, StreamRng, rng, seed_of};

/// The name the evaluation table gives the trained policy.
pub const NAME: &str = "option_mappo";

/// One iteration's decisions, flat: o_i, the value's input, the choice, the advantage and the
/// return target.
#[derive(Default)]
struct Batch {
    obs: Vec<f32>,
    value_in: Vec<f32>,
    choice: Vec<usize>,
    advantage: Vec<f32>,
    target: Vec<f32>,
}

/// A UAV's decisions in one episode, before their advantages are known.
#[derive(Default, Clone)]
struct Trajectory {
    obs: Vec<f32>,
    value_in: Vec<f32>,
    choice: Vec<usize>,
    ret: Vec<f64>,
    discount: Vec<f64>,
}

impl Trajectory {
    fn len(&self) -> usize {
        self.choice.len()
    }
}

/// GAE over one UAV's decisions of one episode: decision j earned `ret[j]` over τ_j steps,
/// `discount[j]` = γ^τ_j; `values[j]` is V at its start and `values[len]` V at the episode's
/// end (the time limit truncates, so the last decision bootstraps from it). Returns
/// (A_j, A_j + V_j) per decision, with δ_j = R_j + γ^τ_j V_{j+1} − V_j and
/// A_j = δ_j + γ^τ_j λ A_{j+1}.
pub fn gae(ret: &[f64], discount: &[f64], values: &[f32], lambda: f64) -> Vec<(f32, f32)> {
    let n = ret.len();
    assert_eq!(
        values.len(),
        n + 1,
        "gae: one value per decision and one at the end"
    );
    let mut out = vec![(0.0, 0.0); n];
    let mut next = 0.0f64;
    for j in (0..n).rev() {
        let v = f64::from(values[j]);
        let delta = ret[j] + discount[j] * f64::from(values[j + 1]) - v;
        next = delta + discount[j] * lambda * next;
        out[j] = (next as f32, (next + v) as f32);
    }
    out
}

/// The actor and the value, their optimisers and the buffers of one update.
struct Learner {
    actor: Mlp,
    value: Mlp,
    actor_adam: Adam,
    value_adam: Adam,
    m: OptionMappoConfig,
    grad_clip: f32,
    targets: Targets,
    mask: Option<Range<usize>>,
    cache: Cache,
    grad_actor: Vec<f32>,
    grad_value: Vec<f32>,
    x: Vec<f32>,
    probs: Vec<f32>,
    d_out: Vec<f32>,
}

impl Learner {
    /// log π(choice | o) under the current actor for every decision of `batch`.
    fn log_probs(&mut self, batch: &Batch, obs_dim: usize) -> Vec<f32> {
        let n = batch.choice.len();
        let n_a = self.actor.n_out();
        let logits = self.actor.forward(&batch.obs, n, &mut self.cache);
        let mut p = vec![0.0; n_a];
        (0..n)
            .map(|r| {
                let o = &batch.obs[r * obs_dim..(r + 1) * obs_dim];
                let (t, m) = (&self.targets, &self.mask);
                softmax_where(
                    &logits[r * n_a..(r + 1) * n_a],
                    |a| t.available(m, o, a),
                    &mut p,
                );
                p[batch.choice[r]].max(1e-12).ln()
            })
            .collect()
    }

    /// `epochs` × `minibatches` PPO steps; returns the mean (actor, value) loss.
    fn update(&mut self, batch: &mut Batch, obs_dim: usize, rng: &mut StreamRng) -> (f32, f32) {
        let n = batch.choice.len();
        let n_a = self.actor.n_out();
        let v_dim = batch.value_in.len() / n.max(1);
        let mean = batch.advantage.iter().sum::<f32>() / n as f32;
        let sd = (batch
            .advantage
            .iter()
            .map(|a| (a - mean).powi(2))
            .sum::<f32>()
            / n as f32)
            .sqrt()
            .max(1e-6);
        batch
            .advantage
            .iter_mut()
            .for_each(|a| *a = (*a - mean) / sd);
        let old = self.log_probs(batch, obs_dim);
        let mut order: Vec<usize> = (0..n).collect();
        let (mut actor_loss, mut value_loss, mut steps) = (0.0, 0.0, 0);
        let eps = self.m.clip as f32;
        for _ in 0..self.m.epochs {
            order.shuffle(rng);
            for mb in order.chunks(n.div_ceil(self.m.minibatches)) {
                let b = mb.len();
                // The actor: −min(ρA, clip(ρ, 1 ± ε)A) − c_H·H(π), averaged over the minibatch.
                self.x.clear();
                for &r in mb {
                    self.x
                        .extend_from_slice(&batch.obs[r * obs_dim..(r + 1) * obs_dim]);
                }
                let logits = self.actor.forward(&self.x, b, &mut self.cache);
                self.d_out.clear();
                self.d_out.resize(b * n_a, 0.0);
                self.probs.resize(n_a, 0.0);
                for (k, &r) in mb.iter().enumerate() {
                    let o = &batch.obs[r * obs_dim..(r + 1) * obs_dim];
                    let (t, m) = (&self.targets, &self.mask);
                    softmax_where(
                        &logits[k * n_a..(k + 1) * n_a],
                        |a| t.available(m, o, a),
                        &mut self.probs,
                    );
                    let p = &self.probs;
                    let a = batch.choice[r];
                    let adv = batch.advantage[r];
                    let ratio = (p[a].max(1e-12).ln() - old[r]).exp();
                    let clipped =
                        (adv > 0.0 && ratio > 1.0 + eps) || (adv < 0.0 && ratio < 1.0 - eps);
                    let entropy: f32 = -p
                        .iter()
                        .filter(|&&q| q > 0.0)
                        .map(|&q| q * q.ln())
                        .sum::<f32>();
                    actor_loss += -(ratio * adv).min(ratio.clamp(1.0 - eps, 1.0 + eps) * adv)
                        - self.m.entropy as f32 * entropy;
                    let d = &mut self.d_out[k * n_a..(k + 1) * n_a];
                    for (j, dj) in d.iter_mut().enumerate() {
                        if p[j] == 0.0 {
                            continue;
                        }
                        let indicator = if j == a { 1.0 } else { 0.0 };
                        // ∂(−ρA)/∂z_j = −ρA(1[j = a] − p_j), zero where the clip binds.
                        let surrogate = if clipped {
                            0.0
                        } else {
                            -ratio * adv * (indicator - p[j])
                        };
                        // ∂(−c_H H)/∂z_j = c_H p_j (ln p_j + H).
                        let bonus = self.m.entropy as f32 * p[j] * (p[j].ln() + entropy);
                        *dj = (surrogate + bonus) / b as f32;
                    }
                }
                self.grad_actor.iter_mut().for_each(|g| *g = 0.0);
                self.actor
                    .backward(&mut self.cache, &self.d_out, &mut self.grad_actor, None);
                clip_grad_norm(&mut self.grad_actor, self.grad_clip);
                self.actor_adam
                    .step(self.actor.params_mut(), &self.grad_actor);
                // The value: ½(V − G)².
                self.x.clear();
                for &r in mb {
                    self.x
                        .extend_from_slice(&batch.value_in[r * v_dim..(r + 1) * v_dim]);
                }
                let v = self.value.forward(&self.x, b, &mut self.cache);
                self.d_out.clear();
                for (k, &r) in mb.iter().enumerate() {
                    let e = v[k] - batch.target[r];
                    value_loss += 0.5 * e * e;
                    self.d_out.push(e / b as f32);
                }
                self.grad_value.iter_mut().for_each(|g| *g = 0.0);
                self.value
                    .backward(&mut self.cache, &self.d_out, &mut self.grad_value, None);
                clip_grad_norm(&mut self.grad_value, self.grad_clip);
                self.value_adam
                    .step(self.value.params_mut(), &self.grad_value);
                steps += b;
            }
        }
        (actor_loss / steps as f32, value_loss / steps as f32)
    }
}

/// Trains for `episodes` episodes, `lab.option_dqn.envs` to an iteration, logging each to
/// `metrics_csv`. Training episode seeds are those of actor 0 of a MADDPG run of
/// the same seed, disjoint from the evaluation's.
pub fn train(
    c: &Config,
    spec: &EnvSpec,
    run_seed: u64,
    episodes: u64,
    metrics_csv: &Path,
    progress: &mut dyn FnMut(u64, &Totals),
) -> io::Result<Trained> {
    let lab = LabConfig::of(c);
    let (o, m) = (lab.option_dqn, lab.option_mappo);
    let started = Instant::now();
    let mut init = rng(run_seed, Stream::Init, 0);
    let mut envs: Vec<Env> = (0..o.envs).map(|_| Env::with_spec(c, spec)).collect();
    let (n_uavs, obs_dim, state_dim) = (envs[0].dims.n_uavs, envs[0].dims.obs, envs[0].dims.state);
    let v_dim = state_dim + obs_dim;
    let targets = Targets::new(c);
    let net = |n_in: usize, n_out: usize, init: &mut StreamRng| {
        let mut sizes = vec![n_in];
        sizes.extend(&m.hidden);
        sizes.push(n_out);
        Mlp::new(
            MlpShape {
                sizes,
                head: Head::Linear,
            },
            init,
        )
    };
    let actor = net(obs_dim, targets.len(), &mut init);
    let value = net(v_dim, 1, &mut init);
    let mut learner = Learner {
        actor_adam: Adam::new(actor.n_params(), m.lr as f32),
        value_adam: Adam::new(value.n_params(), m.lr as f32),
        grad_actor: vec![0.0; actor.n_params()],
        grad_value: vec![0.0; value.n_params()],
        m: m.clone(),
        grad_clip: o.grad_clip as f32,
        mask: o.mask_active_cells.then(|| {
            spec.obs
                .range(CellStates::NAME)
                .expect("o_i has the cell states")
        }),
        targets,
        cache: Cache::new(),
        x: Vec::new(),
        probs: Vec::new(),
        d_out: Vec::new(),
        actor,
        value,
    };
    let mut policies: Vec<OptionPolicy> = (0..o.envs)
        .map(|_| {
            let mut p = OptionPolicy::new(c, &o, learner.actor.clone()).named(NAME);
            p.draw = Draw::Softmax;
            p
        })
        .collect();
    let mut shuffle = rng(run_seed, Stream::Replay, 0);
    let mut metrics = MetricsWriter::open(metrics_csv)?;
    let mut totals = Totals::new();
    let mut actions = vec![Action::default(); n_uavs];
    let mut state = vec![0f32; state_dim];
    let mut obs = vec![0f32; obs_dim];
    let (mut finished, mut updates) = (0u64, 0u64);
    while finished < episodes {
        // Play one episode in each environment (fewer in the last iteration) with the current
        // actor.
        let playing = (episodes - finished).min(o.envs as u64) as usize;
        let mut trajectories = vec![Trajectory::default(); playing * n_uavs];
        let mut ends = vec![Vec::new(); playing * n_uavs];
        for (e, (env, p)) in envs.iter_mut().zip(&mut policies).take(playing).enumerate() {
            let k = finished + e as u64;
            env.reset(train_episode_seed(run_seed, 0, k));
            p.reset(env, seed_of(run_seed, Stream::Exploration, k));
            p.q.params_mut().copy_from_slice(learner.actor.params());
            let mut acc = EpisodeAccumulator::default();
            let tr = &mut trajectories[e * n_uavs..(e + 1) * n_uavs];
            loop {
                env.global_state(&mut state);
                let mut started_now = vec![false; n_uavs];
                p.act_with(env, &mut actions, |i, _, o_i| {
                    let t = &mut tr[i];
                    t.obs.extend_from_slice(o_i);
                    t.value_in.extend_from_slice(&state);
                    t.value_in.extend_from_slice(o_i);
                    t.ret.push(0.0);
                    t.discount.push(1.0);
                    started_now[i] = true;
                });
                for (i, t) in tr.iter_mut().enumerate() {
                    if started_now[i] {
                        t.choice.push(p.choice(i).expect("just decided"));
                    }
                }
                let info = env.step(&actions);
                acc.add(&info);
                for (t, &r) in tr.iter_mut().zip(env.rewards()) {
                    let j = t.len() - 1;
                    t.ret[j] += t.discount[j] * r;
                    t.discount[j] *= m.gamma;
                }
                if info.done {
                    env.global_state(&mut state);
                    for i in 0..n_uavs {
                        env.observation(i, &mut obs);
                        let end = &mut ends[e * n_uavs + i];
                        end.extend_from_slice(&state);
                        end.extend_from_slice(&obs);
                    }
                    break;
                }
            }
            metrics.write(
                k + 1,
                0,
                &acc.finish(),
                &mut totals,
                updates,
                started.elapsed().as_secs_f64(),
            )?;
            progress(k + 1, &totals);
        }
        finished += playing as u64;
        // Advantages under the value before this iteration's update.
        let mut batch = Batch::default();
        for (t, end) in trajectories.iter().zip(&ends) {
            let mut x = t.value_in.clone();
            x.extend_from_slice(end);
            let values = learner
                .value
                .forward(&x, t.len() + 1, &mut learner.cache)
                .to_vec();
            let a = gae(&t.ret, &t.discount, &values, m.gae_lambda);
            for (j, (adv, target)) in a.into_iter().enumerate() {
                batch
                    .obs
                    .extend_from_slice(&t.obs[j * obs_dim..(j + 1) * obs_dim]);
                batch
                    .value_in
                    .extend_from_slice(&t.value_in[j * v_dim..(j + 1) * v_dim]);
                batch.choice.push(t.choice[j]);
                batch.advantage.push(adv);
                batch.target.push(target);
            }
        }
        let (actor_loss, value_loss) = learner.update(&mut batch, obs_dim, &mut shuffle);
        let mut stats = UpdateStats::default();
        stats.push(value_loss, actor_loss, f32::NAN);
        totals.add_update(&stats);
        updates += 1;
    }
    metrics.sync()?;
    let mut policy = OptionPolicy::new(c, &o, learner.actor).named(NAME);
    policy.draw = Draw::Greedy;
    Ok(Trained {
        policy,
        episodes: finished,
        updates,
        wall_s: started.elapsed().as_secs_f64(),
    })
}
